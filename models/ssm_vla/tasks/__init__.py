"""The language-conditioned task suite (tasks, facts, scene variants) and episode planning: the one definition
the simulator, the evaluation and data collection share."""
