"""benchmarks/goal_injection.py's summary of the goal head's point errors."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from goal_injection import point_error_summary  # noqa: E402


def test_goal_injection_summarises_each_episodes_median_point_error():
    # a long episode does not outweigh the others: per episode first, then over episodes
    rows = [{"point_errors_mm": [[10, 80], [20, 90], [30, 100]]}, {"point_errors_mm": [[900, 900]] * 50},
            {"point_errors_mm": [[40, 60]]}, {"success": True}]
    s = point_error_summary(rows)
    assert s["block"]["median"] == 4.0 and s["goal"]["median"] == 9.0 and s["goal"]["episodes"] == 3
    assert point_error_summary([{"point_errors_mm": []}]) == {}
