"""`make demo`'s core part runs end to end and its numbers mean what the report says."""

import json

from lt_core.tools import demo


def test_demo_writes_report_and_robust_methods_win(tmp_path):
    assert demo.main(["--out", str(tmp_path), "--frames", "40", "--skip-network"]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    rows = {
        r["method"].split(" ")[0] + (" weighted" if "weighted" in r["method"] else ""): r
        for r in report["triangulation"]
    }
    # Gross 2D errors wreck the plain DLT; RANSAC and confidence weights resist them.
    assert rows["RANSAC"]["mpjpe_mm"] < 0.5 * rows["DLT"]["mpjpe_mm"]
    assert rows["DLT weighted"]["mpjpe_mm"] < rows["DLT"]["mpjpe_mm"]
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    assert "MPJPE" in (tmp_path / "report.md").read_text()
