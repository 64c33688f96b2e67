"""What a run leaves: its folder (fresh, locked, written atomically), metrics, timing, plots and tables."""
