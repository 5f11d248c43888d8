"""``rewind``: what a killed process left after the resume point is removed, including half-written temporaries."""

from __future__ import annotations

from baselines.jobs.resume import RESUME_DIR, rewind


def test_rewind_drops_later_checkpoints_and_cut_short_temporaries(tmp_path):
    run = tmp_path / "run"
    for sub in ("checkpoints", RESUME_DIR, "tb"):
        (run / sub).mkdir(parents=True)
    keep = ["model_0_steps.zip", "model_128_steps.zip"]
    for name in [*keep, "model_256_steps.zip", ".model_256_steps.zip.k3j2.tmp"]:
        (run / "checkpoints" / name).write_bytes(b"x")
    for name in ["model_128_steps.zip", "model_128_steps.state", "model_256_steps.zip", ".model_256_steps.state.ab.tmp"]:
        (run / RESUME_DIR / name).write_bytes(b"x")
    (run / ".manifest.json.zz.tmp").write_text("{")
    (run / "monitor.csv").write_bytes(b"header\nrow1\nrow2-after-the-point\n")
    manifest = {"resume_points": [{"steps": 128}, {"steps": 256}]}
    rewind(run, {"steps": 128, "monitor_bytes": len(b"header\nrow1\n"), "tb_step": 128}, manifest)
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == keep
    assert sorted(p.name for p in (run / RESUME_DIR).iterdir()) == ["model_128_steps.state", "model_128_steps.zip"]
    assert not list(run.glob(".*.tmp"))
    assert (run / "monitor.csv").read_bytes() == b"header\nrow1\n"
    assert manifest["resume_points"] == [{"steps": 128}]
