"""The one comparison of two runs' metrics (``metrics.json``, or ``RunResult.metrics``): every
key of the first equal in the second, but for what differs between runs by design."""

from __future__ import annotations

# Not expected to match: wall-clock figures, and Mt*, which the plant sees only in CTRL_STATUS
# (every 100 ms, 20 N m steps) where the SIL runner records every period's full value; and what
# names the run rather than its result (its id, how it ran).
NOT_COMPARED = {"wall_time_s", "realtime_factor", "solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us",
                "max_abs_yaw_moment_Nm", "controller", "run_id", "status", "status_reason", "mode", "bus", "brakes",
                "nodes", "decel_given_up_mps2"}  # fmt: skip  (decel_given_up: the controller's own account, not on the bus)


def metrics_differ(want: dict, got: dict, *, also: frozenset[str] | set[str] = frozenset()) -> dict:
    """``{key: (want's, got's)}`` for each key of ``want`` that ``got`` does not hold equal, the
    keys of ``NOT_COMPARED`` and ``also`` left out: empty where the runs agree."""
    skip = NOT_COMPARED | set(also)
    return {k: (want[k], got.get(k)) for k in want if k not in skip and want[k] != got.get(k)}
