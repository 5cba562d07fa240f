"""Headless scripts of the MuJoCo simulator: render_episode, doctor, calibration."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.measurement_model import fit_measurement_model
from policies.experiments import render_episode
from policies.experiments.variance_calibration import collect_samples
from sim.mujoco import doctor

ROOT = Path(__file__).resolve().parents[1]


def test_render_episode_scripted_trajectory(tmp_path):
    waypoints = tmp_path / "path.json"
    waypoints.write_text(json.dumps([[1.0, 0.0], [2.0, 1.0], [2.0, 2.0]]))
    out = tmp_path / "render"
    assert render_episode.main(["--landmarks", "3", "--trajectory", str(waypoints), "--out", str(out)]) == 0
    log = json.loads((out / "episode.json").read_text())
    assert [s["agent"] for s in log["steps"][:3]] == [[1.0, 0.0], [2.0, 1.0], [2.0, 2.0]]
    depth = cv2.imread(str(out / "frames" / "depth_000.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and abs(int(np.median(depth)) - 6000) < 5  # the ground, in mm
    seg = cv2.imread(str(out / "frames" / "seg_000.png"), cv2.IMREAD_UNCHANGED)
    assert seg.shape == depth.shape and seg.max() <= 3
    assert (out / "episode.mp4").stat().st_size > 0


def test_render_episode_rejects_bad_trajectory(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("[[1, 2, 3]]")
    assert render_episode.main(["--trajectory", str(bad), "--out", str(tmp_path / "o")]) == 2


def test_calibration_samples_fit():
    samples = collect_samples(2, noise_levels=(0.0, 0.05))
    assert len(samples["pixels"]) >= 6 and np.all(samples["sq_error"] < 0.03**2)
    model = fit_measurement_model(samples["pixels"], samples["noise_std"], samples["sq_error"])
    assert model.variance(100, 0.05) < 0.03**2


@pytest.mark.slow
def test_doctor_reports_a_working_backend(tmp_path):
    report = tmp_path / "doctor.json"
    assert doctor.main(["--frames", "5", "--json", str(report)]) == 0
    doc = json.loads(report.read_text())
    assert any(b["works"] for b in doc["backends"].values())
    assert set(doc["fps"]) == {"64", "128", "256"}
