"""numba kernels: the warm-up that compiles every kernel a command can call (python -m hil.kernels.warm)."""
