"""``softhand run --dry-run`` and ``softhand replay --print`` in-process (no device, no viewer)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from softhand.cli import main

ROOT = Path(__file__).resolve().parents[2]
BIDIR = ROOT / "examples" / "trials" / "bidirectional_grasp.toml"


def test_dry_run_prints_the_timeline(capsys):
    assert main(["run", str(BIDIR), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "total duration: 9.70 s at most (1 wait step(s) planned at their timeout)" in out
    assert "F3: 0.00→0  5.30→0  6.80→-45" in out


def test_dry_run_json(capsys):
    assert main(["run", str(BIDIR), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["total_s"] == pytest.approx(9.7)
    assert [m[1] for m in plan["marks"]] == ["rest", "grasp", "hold", "bidirectional", "release"]
    assert min(plan["setpoints_kpa"]["F4"]) == -45


def test_bad_trial_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[trial]\nname = "x"\n[[steps]]\nkind = "hold"\nduration_s = -3\n')
    assert main(["run", str(bad), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert (
        err == f"softhand: error: {bad}:5: step 1 (hold): duration_s = -3 s is negative; durations are >= 0\n"
    )


def test_replay_names_the_viewer_command(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    assert main(["replay", str(run), "--print"]) == 2  # no recording there
    assert "no trial.rrd" in capsys.readouterr().err
    (run / "trial.rrd").write_bytes(b"")
    assert main(["replay", str(run), "--print", "--web"]) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith(f"{run / 'trial.rrd'} --serve-web")


def test_angle_wait_without_vision_is_refused_before_connecting(tmp_path, capsys, monkeypatch):
    import hal

    def no_connect(*a, **k):
        raise AssertionError("connected to a rig for a trial that cannot run")

    monkeypatch.setattr(hal, "open_rig", no_connect)
    t = tmp_path / "angle.toml"
    t.write_text(
        '[trial]\nname = "x"\n[[steps]]\nkind = "wait"\nuntil = "F4_theta_deg <= -10"\ntimeout_s = 1\n'
    )
    assert main(["run", str(t), "--no-vision"]) == 2
    assert f"{t}:5: step 1 (wait): waits on F4_theta_deg" in capsys.readouterr().err


def test_demo_figures_carry_the_promised_keys_and_analysis_runs(tmp_path):
    from sim.synthetic_run import write_synthetic_run
    from softhand.commands.demo import analyse, demo_figures

    run = write_synthetic_run(tmp_path / "run", duration_s=6.0, fps=10.0, rrd=False)
    summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").exists() else {}
    summary.update(
        run_dir=str(run),
        duration_s=6.0,
        counts={"samples": 600, "frames": 60, "reconstructed": 57},
        reconstruction_rate=0.95,
        ground_truth={"bending_error_deg": {"median": 0.5, "p95": 2.0, "n": 300}, "frames_compared": 57},
        faults=[],
    )
    figures = demo_figures(summary)
    for key in (
        "run_dir",
        "duration_s",
        "samples",
        "frames",
        "reconstruction_rate",
        "bending_error_deg",
        "faults",
    ):
        assert key in figures
    assert figures["bending_error_deg"]["median"] == 0.5 and figures["bending_error_deg"]["p95"] == 2.0
    report = analyse(run, plots=False)  # the figures are drawn by the demo's system test
    assert Path(report["report_html"]).exists()


def test_replay_binds_to_loopback_and_needs_a_display_or_web(tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    (run / "trial.rrd").write_bytes(b"")
    assert main(["replay", str(run), "--print", "--web"]) == 0
    assert "--bind 127.0.0.1" in capsys.readouterr().out, "rerun's own default is every interface"
    assert main(["replay", str(run), "--print", "--bind", "0.0.0.0"]) == 0
    assert "--bind 0.0.0.0" in capsys.readouterr().out
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(run)]) == 2
    err = capsys.readouterr().err
    assert "no display here" in err and "--web" in err


def test_the_run_summary_tells_dropped_from_failed_and_the_demo_says_what_next(capsys):
    from softhand.commands.demo import demo_figures, print_next_steps
    from softhand.commands.run import print_summary

    summary = {
        "run_dir": "runs/x",
        "final_state": "done",
        "counts": {"samples": 500, "frames": 150, "reconstructed": 120, "dropped": 25, "failed": 5},
        "reconstruction_rate": 0.8,
        "ground_truth": {
            "frames_compared": 120,
            "bending_error_deg": {"median": 0.5, "p95": 1.5, "n": 720},
            "deflection_error_deg": {"median": 1.0, "p95": 4.0, "n": 400},
            "deflection_min_theta_deg": 10.0,
        },
        "faults": [],
    }
    print_summary(summary)
    print_next_steps("runs/x", {"report_html": "runs/x/analysis/report.html"})
    out = capsys.readouterr().out
    assert "120 reconstructed (80.0%), 25 dropped (the reconstruction was busy), 5 failed (no pose)" in out
    assert "deflection error vs simulator truth (400 finger values with |θ| ≥ 10°)" in out
    assert "p95 4.00°" in out and "generated human grasp" in out
    assert "softhand replay runs/x" in out and "open runs/x/analysis/report.html" in out
    figures = demo_figures(summary)
    assert (figures["dropped_frames"], figures["failed_frames"]) == (25, 5)
    assert figures["deflection_error_deg"]["p95"] == 4.0
