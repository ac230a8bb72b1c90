"""The command line: real output files; bad input exits 2 with one line, no traceback."""

import json
import os
import re
import subprocess
import sys

import matplotlib.image as mpimg
import numpy as np
import pytest

from lgas_jax._src.interface.cli.main import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _lgas(*args, cwd=None, timeout=600, **env_vars):
    env = dict(os.environ, JAX_PLATFORMS="cpu", **env_vars)
    if "LGAS_COMPILE_CACHE" in env_vars:  # an inherited JAX setting would override the test's
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return subprocess.run([sys.executable, "-m", "lgas_jax._src.interface.cli.main", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def _png(path, shape=None):
    img = mpimg.imread(path)
    if shape is not None:
        assert img.shape[:2] == shape, (path, img.shape)
    assert img[..., :3].std() > 0.03, f"{path} looks blank"
    return img


def test_render_writes_the_overview(tmp_path):
    out = tmp_path / "r"
    p = _lgas("render", "--out", str(out))
    assert p.returncode == 0, p.stderr
    _png(out / "overview.png", (180, 320))
    info = json.loads((out / "overview.json").read_text())
    assert "purple pringles can" in p.stdout
    assert len(info["visible"]) >= 5
    # the viewpoint reads as rounded metres, not a float32 repr
    assert re.search(r"camera \(-?\d+\.\d\d, -?\d+\.\d\d, -?\d+\.\d\d\) m looking at \(",
                     p.stdout), p.stdout
    assert not re.search(r"\d\.\d{5,}", p.stdout), p.stdout
    assert len(info["view"]) == 6 and all(round(x, 4) == x for x in info["view"])


def test_demo_end_to_end(tmp_path):
    """`lgas demo` on the embedded scene with the shipped weights: what it prints and writes."""
    out = tmp_path / "demo"
    (out / "images").mkdir(parents=True)  # an earlier, longer demo's leftovers
    (out / "summary.json").write_text("{}")
    (out / "images" / "I42.png").write_bytes(b"")
    p = _lgas("demo", "--out", str(out))  # its time: bench/cold_start.py
    assert p.returncode == 0, p.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["prompt"] == "show me behind the purple cylinder" and s["prompt_origin"] == "default"
    assert s["parsed"]["direction"] == "behind" and s["parsed"]["anchor_words"] == [
        "purple", "cylinder"]
    assert s["anchor"]["label"] == "purple pringles can"
    assert 'anchor: "purple cylinder" -> obj_' in p.stdout and "direction: behind" in p.stdout
    # every step printed, every image written, numbers consistent
    steps = s["steps"]
    assert len(steps) >= 1 and s["unique_viewpoints"] >= 1
    assert len(s["images"]) == len(steps) + 1 and s["images"][0] == "overview.png"
    for k, st in enumerate(steps, start=1):
        assert f"I{k} " in p.stdout or f"I{k:<2d}" in p.stdout
        _png(out / st["image"], (180, 320))
        assert 0.0 <= st["coverage"] <= 1.0
        assert (st["removed"] is None) == (st["removed_label"] is None)
    cov = [s["coverage0"]] + [st["coverage"] for st in steps]
    assert np.all(np.diff(cov) >= -1e-6), "coverage never falls: labels only rise"
    assert s["final_coverage"] == pytest.approx(cov[-1])
    assert s["success"] == (s["final_coverage"] >= s["c_max"])
    assert s["objects_moved"] == sum(st["removed"] is not None for st in steps)
    assert sum(len(v) for v in s["removed_per_viewpoint"]) == s["objects_moved"]
    assert s["roi"]["voxels"] > 0 and len(s["roi"]["box"]) == 2
    assert s["seconds"]["compile"] > 0 and s["seconds"]["planning"] > 0
    # the robot time, planned in the demo's worker process, reached the summary and the verdict
    robot = s["seconds"]["robot_modelled"]
    assert np.isfinite(robot) and robot > 0 and s["seconds"]["robot_breakdown"]["total"] == robot
    assert f"robot time (planned motions) {robot:.1f} s" in p.stdout
    for name in ("overview", "images_sheet", "coverage_plot", "scene_figure"):
        _png(out / s["files"][name])
    _png(out / "overview.png", (180, 320))
    assert ("SUCCESS" if s["success"] else "FAILED") in p.stdout
    assert f"overwriting the earlier demo in {out} (summary.json, 1 step image(s)" in p.stdout
    assert not (out / "images" / "I42.png").exists()
    assert s["distinct_objects_moved"] <= s["objects_moved"]
    assert (s["distinct_objects_moved"] > 0) == (s["objects_moved"] > 0)
    assert (f"{s['objects_moved']} removal(s) of {s['distinct_objects_moved']} distinct "
            "object(s)") in p.stdout
    # the 3D scene: a frustum per viewpoint, the ROI box, and the observed ROI voxels as points
    # whose share of the ROI is the episode's final coverage
    import trimesh

    glb = trimesh.load(out / s["files"]["scene_glb"])
    frusta = sorted(k for k in glb.geometry if k.startswith("frustum_"))
    assert frusta == sorted(f"frustum_v{i}" for i in range(s["unique_viewpoints"] + 1))
    np.testing.assert_allclose(glb.geometry["roi_box"].bounds, s["roi"]["box"], atol=1e-6)
    seen = len(glb.geometry["voxels_roi_seen"].vertices)
    unseen = len(glb.geometry["voxels_roi_unseen"].vertices) if (
        "voxels_roi_unseen" in glb.geometry) else 0
    assert seen + unseen == s["roi"]["voxels"]
    assert seen / (seen + unseen) == pytest.approx(s["final_coverage"], abs=1e-6)


def test_bad_prompt_exits_2_with_one_line(tmp_path):
    for prompt, words in (("show me the moon", "direction"),
                          ("show me behind the red cylinder", "red"),
                          ("show me behind the box", "ambiguous")):
        p = _lgas("demo", prompt, "--out", str(tmp_path / "d"))
        assert p.returncode == 2, (prompt, p.stderr)
        line = _one_line(p.stderr)
        assert line.startswith("lgas demo: ") and words in line, line
    assert not (tmp_path / "d").exists(), "a bad prompt writes nothing"


def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys):
    for args in (["nonsense"], ["demo", "--method", "nope"]):  # the real process, once
        p = _lgas(*args)
        assert p.returncode == 2, (args, p.stderr)
        assert _one_line(p.stderr).startswith("lgas"), (args, p.stderr)
    for args in (["render", "--width", "-3"], ["render", "--width", "abc"], ["demo", "a", "b"],
                 ["demo", "--width", "1"], ["generate", "--shard-size", "7", "--samples", "10"],
                 ["generate", "--devices", "64"], ["generate", "--devices", "0"],
                 ["generate", "--samples", "0"], ["train"],
                 ["train", "--data", str(tmp_path / "missing")],
                 ["train", "--data", str(tmp_path), "--lr", "-1"],
                 ["train", "--data", str(tmp_path), "--net", "[1]"],
                 ["evaluate", "--n-scenes", "0"], ["evaluate", "--methods", "nope"],
                 ["evaluate", "--timing", "sometimes"]):
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert _one_line(err).startswith("lgas"), (args, err)


def test_every_command_explains_itself(capsys):
    for cmd in ("demo", "render", "generate", "train", "evaluate"):
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0
        text = capsys.readouterr().out
        assert f"usage: lgas {cmd}" in text and "--out" in text, cmd
        if cmd in ("generate", "train", "evaluate"):
            assert "--seed" in text and "--devices" in text, cmd
    assert main([]) == 2
    assert "demo" in capsys.readouterr().out


def test_compile_cache_is_kept_between_runs_and_can_be_turned_off(tmp_path):
    cache = tmp_path / "xla"
    p = _lgas("render", "--out", str(tmp_path / "a"), LGAS_COMPILE_CACHE=str(cache))
    assert p.returncode == 0, p.stderr
    first = {f.name for f in cache.iterdir()}
    assert any(n.startswith("jit__render") for n in first), first
    p = _lgas("render", "--out", str(tmp_path / "b"), LGAS_COMPILE_CACHE=str(cache))
    assert p.returncode == 0, p.stderr
    assert {f.name for f in cache.iterdir()} == first  # loaded, nothing compiled anew
    assert _png(tmp_path / "a" / "overview.png").tobytes() == _png(
        tmp_path / "b" / "overview.png").tobytes()
    off = tmp_path / "off"
    p = _lgas("render", "--out", str(tmp_path / "c"), LGAS_COMPILE_CACHE="off",
              XDG_CACHE_HOME=str(off))
    assert p.returncode == 0, p.stderr
    assert not (off / "lgas_jax").exists()  # (matplotlib keeps its font cache there too)


def test_compile_cache_dir_resolution(monkeypatch, tmp_path):
    from lgas_jax._src.interface.cli.main import compile_cache_dir

    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.delenv("LGAS_COMPILE_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compile_cache_dir() == os.path.join(str(tmp_path), "lgas_jax", "xla")
    monkeypatch.setenv("LGAS_COMPILE_CACHE", "off")
    assert compile_cache_dir() is None
    monkeypatch.setenv("LGAS_COMPILE_CACHE", str(tmp_path / "mine"))
    assert compile_cache_dir() == str(tmp_path / "mine")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", "/somewhere")
    assert compile_cache_dir() == "/somewhere"  # JAX's own setting wins


def test_generate_then_train(tmp_path, capsys):
    """`lgas generate` makes a resumable dataset; `lgas train` trains on one (tiny net)."""
    data = tmp_path / "data"
    args = ["generate", "--samples", "12", "--shard-size", "4", "--situations", "1", "--views",
            "4", "--batch-scenes", "1", "--width", "32", "--height", "18", "--out", str(data),
            "--no-progress"]
    assert main(args) == 0
    manifest = json.loads((data / "manifest.json").read_text())
    assert manifest["n_samples"] == 12 and manifest["complete"]
    assert main(args) == 0  # rerun: complete already, same manifest
    assert json.loads((data / "manifest.json").read_text()) == manifest

    sys.path.insert(0, os.path.dirname(__file__))
    from synthetic_data import SMALL_VOXEL, make_synthetic

    from lgas_jax._src.data import samples as S

    syn = tmp_path / "syn"
    S.generate_dataset(syn, lambda key, i: make_synthetic(key, 24, samples_per_scene=3,
                                                          scene_id_offset=100 * i),
                       144, 24, seed=0, config={"voxel": SMALL_VOXEL}, progress=False)
    capsys.readouterr()
    net = json.dumps({"channels": [4, 8], "latent_channels": 4, "latent": 32})
    assert main(["train", "--data", str(syn), "--kind", "roi", "--out", str(tmp_path / "run"),
                 "--epochs", "1", "--batch", "32", "--net", net, "--no-progress"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out[:out.rindex("}") + 1])
    assert summary["kind"] == "roi" and summary["epoch"] == 1 and "test" in summary
    assert (tmp_path / "run" / "best.msgpack").exists()
