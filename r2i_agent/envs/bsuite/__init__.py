"""BSuite memory and credit-assignment tasks, ported to gymnasium with bsuite 0.3.6 semantics."""
