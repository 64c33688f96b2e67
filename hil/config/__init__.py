"""Configuration: the TOML files a user writes (scenarios with their faults, campaigns, signal
maps), one reader for all, and the check of a scenario against the DBC's ranges."""
