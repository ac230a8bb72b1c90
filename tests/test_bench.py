"""bench/: the table of the committed results, the speed-up plot, one script run end to end, and
the integration layout study (the benchmarks themselves time nothing here)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "bench"))

from run import main as bench_main  # noqa: E402


def test_bench_refuses_bad_arguments(tmp_path, capsys):
    for args in (["--only", "nope"], ["--from", str(tmp_path)]):
        assert bench_main(args) == 2, args
        err = capsys.readouterr().err
        assert err.startswith("bench/run.py") and len(err.strip().splitlines()) == 1, err


def test_bench_table_of_committed_results(capsys):
    assert bench_main(["--from", os.path.join(ROOT, "bench", "results")]) == 0
    text = capsys.readouterr().out
    assert "| render_cpu | render" in text and "mj_multiRay" in text
    assert "| gmm_cpu | GMM refit" in text and "sklearn" in text
    # a result named with a size after the platform is still read as its benchmark
    assert "| observe_gpu_1024 | integrate, 1024 scenes vmapped" in text
    assert "previous XLA form" in text and "bytes-moved floor" in text
    # the layout study's forms, each checked label for label against the shipped one
    assert "| integrate_forms_cpu | integrate 8 scenes, x_fastest form" in text
    assert "LABELS DIFFER" not in text
    # whole commands against the reference revision, with the episodes compared
    assert "| cold_start_cpu | lgas demo, warm" in text and "(episodes equal: True)" in text


def test_bench_speedup_plot(tmp_path, capsys):
    """--plot draws one bar per measurement that has a reference, its length the ratio the
    table prints; a folder without any reference is a usage error."""
    from bench_table import json_files, rows, speedup_figure
    from run import SCRIPTS

    files = json_files(os.path.join(ROOT, "bench", "results"), SCRIPTS)
    ratios = [r["ratio_value"] for _, r, _ in rows(files) if r["ratio_value"]]
    fig = speedup_figure(files)
    widths = [b.get_width() for b in fig.axes[0].patches]
    assert len(widths) == len(ratios) > 20 and np.allclose(widths, ratios)
    png = tmp_path / "speedup.png"
    assert bench_main(["--from", os.path.join(ROOT, "bench", "results"), "--plot",
                 str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "x_cpu.json").write_text(json.dumps({"a_per_s": 3.0}))
    assert bench_main(["--from", str(tmp_path / "r"), "--plot", str(png)]) == 2
    assert "no measurement with a reference" in capsys.readouterr().err


def test_bench_runs_a_script(tmp_path):
    out = tmp_path / "bench"
    p = subprocess.run([sys.executable, "bench/run.py", "--only", "blocking", "--out", str(out),
                        "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, JAX_PLATFORMS="cpu"))
    assert p.returncode == 0, p.stdout + p.stderr
    assert (out / "blocking.json").exists() and (out / "blocking.log").exists()
    table = (out / "table.md").read_text()
    assert "blocking scores" in table and "NumPy" in table


@pytest.mark.slow  # compiles every integration layout
def test_integration_layout_study_runs_and_agrees(tmp_path):
    """bench/integrate_forms.py end to end on a tiny batch: every layout of the integration
    rule gives the shipped form's labels, timed (the GPU-only Pallas forms aside)."""
    out = tmp_path / "forms.json"
    p = subprocess.run([sys.executable, "bench/integrate_forms.py", "--batch", "2", "--repeats",
                        "1", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    forms = json.loads(out.read_text())["forms"]
    layouts = {"shipped", "x_fastest", "x_fastest_unfenced", "yzx_storage", "redirected"}
    assert set(forms) == layouts | {"diag_one_division", "diag_no_gather", "diag_memory_only"}
    for name in layouts:
        assert forms[name]["equal_to_shipped"] is True and forms[name]["median_s"] > 0, name
    # the diagnostics are not the rule: one division moves at most a few .5 ties, the
    # memory-only and no-gather passes are other rules altogether
    n = 2 * 50 * 70 * 20
    assert forms["diag_one_division"]["differing_voxels"] < 0.001 * n
    assert forms["diag_memory_only"]["differing_voxels"] > 0.01 * n
    assert forms["diag_no_gather"]["differing_voxels"] > 0.01 * n
