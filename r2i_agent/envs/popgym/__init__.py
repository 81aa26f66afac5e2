"""POPGym-style memory tasks, our own numpy implementations with popgym 1.0.7 semantics."""
