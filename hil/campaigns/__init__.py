"""Campaigns: many independent cases on dask (engine), the grid x Monte-Carlo sweep (grid)."""
