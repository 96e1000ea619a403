"""benchmarks/goal_injection.py's summary of the goal head's point errors."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from goal_injection import point_error_summary  # noqa: E402


def test_goal_injection_summarises_point_errors_over_every_step():
    rows = [{"point_errors_mm": [[10, 80], [20, 90]]}, {"point_errors_mm": [[30, 100]]}, {"success": True}]
    s = point_error_summary(rows)
    assert s["block"]["median"] == 2.0 and s["goal"]["median"] == 9.0 and s["goal"]["steps"] == 3
    assert point_error_summary([{"point_errors_mm": []}]) == {}
