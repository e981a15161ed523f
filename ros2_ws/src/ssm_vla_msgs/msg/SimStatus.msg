# The simulator's own state (the PyBullet stand-in behind the Piper driver's interface; a real robot has none):
# once a second, and at once when its scripted expert's state changes. For tools (collection, the sim
# benchmark); /diagnostics carries the same for people.

std_msgs/Header header

# Sim seconds per wall second over the last second (0 until a second has passed).
float64 real_time_factor

# Seconds of sim time since the bridge started.
float64 sim_time_s

# "realtime" (steps on the wall clock) or "lockstep" (steps when the graph has answered each tick).
string timing_mode

# The scripted expert (expert_policy:=true), for the episode expert_episode_id (EpisodeStatus.episode_id).
uint8 EXPERT_OFF = 0       # the bridge runs no expert
uint8 EXPERT_WAITING = 1   # no episode yet
uint8 EXPERT_RUNNING = 2
uint8 EXPERT_FINISHED = 3  # its script ran to the end of the last subtask
uint8 EXPERT_FAILED = 4    # it gave up: expert_message says why
uint8 expert_state
uint32 expert_episode_id

# 1-based subtask the expert is on (0 before its first chunk), and the chunks it has answered this episode.
uint32 expert_subtask
uint64 expert_chunks

# Why it failed; empty otherwise.
string expert_message
