import json
import subprocess
import sys

import numpy as np
import pytest

from eventvo.cli import main
from eventvo.trajectory import Trajectory, write_tum
from eventvo.transforms import quat_normalize


@pytest.fixture()
def files(tmp_path):
    rng = np.random.default_rng(0)
    n = 200
    t = 1_500_000_000_000_000 + np.arange(n) * 50_000
    pos = np.cumsum(rng.normal(size=(n, 3)) * 0.05, axis=0)
    q = quat_normalize(np.cumsum(rng.normal(size=(n, 4)) * 0.05, axis=0) + [0, 0, 0, 1])
    gt, est = tmp_path / "gt.txt", tmp_path / "est.txt"
    write_tum(Trajectory.from_arrays(t, np.c_[pos, q]), gt)
    write_tum(Trajectory.from_arrays(t[::2], np.c_[0.3 * pos[::2] + 0.003 * rng.normal(size=(n // 2, 3)), q[::2]]), est)
    return est, gt


def test_json_output_has_the_documented_keys(files, capsys):
    est, gt = files
    assert main(["eval", str(est), str(gt), "--json", "--rpe-m", "0.5", "--rpe-frames", "1", "3"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("ate_rmse_m", "rot_rmse_deg", "mpe_pct_per_m", "rpe", "coverage", "n_matched", "scale"):
        assert key in d
    assert d["n_matched"] == 100 and set(d["rpe"]) == {"1f", "3f", "0.5m"}
    assert d["scale"] == pytest.approx(1 / 0.3, rel=0.02)
    assert d["ate_rmse_m"] < 0.02 and d["failed"] is False


def test_summary_and_plot(files, tmp_path, capsys):
    est, gt = files
    png = tmp_path / "plot.png"
    assert main(["eval", str(est), str(gt), "--align", "se3", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "ATE" in out and "alignment  se3" in out and f"wrote {png}" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*part*"))


@pytest.mark.parametrize("content", [None, "", "0 1 2 3\n", "1 a b c d e f g\n"])
def test_bad_file_is_a_one_line_error(files, tmp_path, content, capsys):
    est, gt = files
    bad = tmp_path / "bad.txt"
    if content is not None:
        bad.write_text(content)
    assert main(["eval", str(bad), str(gt)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("eventvo: error: ") and str(bad) in lines[0]


def test_bad_ground_truth_from_the_shell(files, tmp_path):
    est, _ = files
    bad = tmp_path / "gt.txt"
    bad.write_text("# only a header\n")
    r = subprocess.run([sys.executable, "-m", "eventvo.cli", "eval", str(est), str(bad)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == f"eventvo: error: {bad}: no poses found (empty trajectory file)"


def test_bad_option_value_is_a_user_error(files, capsys):
    est, gt = files
    assert main(["eval", str(est), str(gt), "--max-gap", "-1"]) == 2
    assert "positive" in capsys.readouterr().err


def test_estimate_outside_the_ground_truth_reports_a_failure(files, tmp_path, capsys):
    est, gt = files
    far = tmp_path / "far.txt"
    far.write_text("1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n3.0 2 1 0 0 0 0 1\n")
    assert main(["eval", str(far), str(gt), "--json"]) == 3  # ran, and the result failed
    d = json.loads(capsys.readouterr().out)
    assert d["failed"] is True and d["n_matched"] == 0 and d["ate_rmse_m"] is None


def test_slider_ground_truth_is_evaluated(tmp_path, capsys):
    """Positions on one line: a finite ATE, the rotation about the line reported undetermined."""
    t = np.arange(50) * 0.02
    gt = tmp_path / "gt.txt"
    est = tmp_path / "est.txt"
    gt.write_text("".join(f"{s:.6f} {0.3 * s:.6f} 0 0 0 0 0 1\n" for s in t))
    est.write_text("".join(f"{s:.6f} 0 {0.1 * s:.6f} 0 0 0 0 1\n" for s in t))
    for align in ("sim3", "se3"):
        code = main(["eval", str(est), str(gt), "--align", align])
        text = capsys.readouterr().out
        assert "undetermined" in text and "R_orient" in text
        ate_cm = float(text.split("ATE ")[1].split("cm")[0])
        assert np.isfinite(ate_cm)
        assert code == (0 if align == "sim3" else 3)  # se3 keeps the wrong scale: the ATE bound fails it
