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

# Seconds: wall time of the last inference, and age of the newest observation when it was used.
float64 last_inference_s
float64 observation_age_s

# Human-readable detail, e.g. why the node is in STATE_ERROR.
string message
