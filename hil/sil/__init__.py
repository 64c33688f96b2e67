"""Software in the loop: the closed loop in one process, as fast as it runs (hil sil, compare, sweeps)."""
