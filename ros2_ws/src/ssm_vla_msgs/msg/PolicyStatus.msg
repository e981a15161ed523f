# Health and state of the policy node, published periodically and on every state change.

uint8 STATE_IDLE = 0       # running, no checkpoint loaded: publishes no actions
uint8 STATE_LOADING = 1    # loading a checkpoint
uint8 STATE_READY = 2      # checkpoint loaded, waiting for an instruction or observations
uint8 STATE_RUNNING = 3    # publishing action chunks
uint8 STATE_PAUSED = 4     # halted on request: publishes no actions
uint8 STATE_ERROR = 5      # cannot run: see `message`

std_msgs/Header header
uint8 state

# Checkpoint path or name in use (empty when none), and the torch device it runs on ("cpu", "cuda:0").
string checkpoint
string device

# Instruction in force (may be empty).
string instruction

# Chunks published since start.
uint64 chunks_published

# Stamp of the newest Observation the node is done with: answered by a chunk, or passed over (not
# due for a replan, paused, refused). A lock-step simulator waits for this or for the chunk.
builtin_interfaces/Time observation_stamp

# Stamp of the newest Observation answered with an action chunk (published before this status). A lock-step
# simulator that also waits for the executor's chunk_receipts knows from it that a chunk is on its way.
builtin_interfaces/Time chunk_stamp

# The sim episode and subtask (EpisodeStatus.episode_id, current_subtask) whose start the node has taken in:
# history cleared, instruction taken. A lock-step simulator waits for this before it sends the frames that
# follow, so a frame of the new subtask never meets the old one's history or instruction. 0, 0 on a robot.
uint32 episode_id
uint32 subtask

# Seconds: wall time of the last inference, and age of the newest observation when it was used.
float64 last_inference_s
float64 observation_age_s

# Human-readable detail, e.g. why the node is in STATE_ERROR.
string message
