"""Full-band identification with the bench simulator (identify/fullband.py, identify/band.py).

One bench recorded from the quarter car's own actuator (`synth.make_actuator_dataset`: paper sf,
resolved equations, 500 Hz, 1 % force noise, 1 um encoder) with a hidden load-dependent friction
mu = 0.05; its contact (k_s = 1e8 N/m, c_s = 2e4 N s/m on b = 385 kg) rings at 81 Hz, above the
loop's default 50 Hz. `identify` runs once on the data's band (cutoff_Hz = 0) with the
refinement (the hook); the solver-failure check reuses its compiled program.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from atid_jax.identify import Settings, identify, load_dataset, load_settings
from atid_jax.identify.fullband import refine
from atid_jax.identify.loop import parameters_of
from atid_jax.identify.sampled_motion import SampledMotion, filtered_derivatives
from atid_jax.identify.synth import make_actuator_dataset

HIDDEN = "effects.load_friction_coefficient=0.05"
K_S, C_S, B, MU = 1.0e8, 2.0e4, 385.0, 0.05  # configs/paper.toml and the hidden effect
MODE_HZ = math.sqrt(K_S / B) / (2 * math.pi)  # 81.1 Hz


@pytest.fixture(scope="module")
def auto(tmp_path_factory):
    folder = make_actuator_dataset(tmp_path_factory.mktemp("fullband") / "sf", "sf", (HIDDEN,))
    return identify(load_dataset(folder), Settings(friction_width_fraction=0.005, cutoff_Hz=0.0))


def test_the_band_is_chosen_from_the_data(auto):
    band = auto.problem.band
    assert band is not None and auto.fullband.band == band
    fs = band.sampling_Hz
    assert fs == pytest.approx(500.0)
    assert 50.0 < band.analysis_Hz <= 0.4 * fs  # the contact's 81 Hz ringing is inside it
    assert MODE_HZ < band.analysis_Hz
    # the displacement is differentiated only where it is above its quantisation noise
    assert 5.0 < band.motion_Hz < band.analysis_Hz
    assert band.quantum_m == pytest.approx(1e-6, rel=1e-6)
    assert band.displacement_noise_psd_m2_Hz == pytest.approx(1e-12 / 12 / 250.0, rel=0.3)
    assert "analysis band" in band.reason and "Motion band" in band.reason


def test_the_loop_ranks_on_the_band_and_finds_the_contact(auto):
    # above 50 Hz: the rigid model's missing contact mode is the first effect found
    assert auto.added[0]["name"] == "series_compliance"
    p = parameters_of(auto.problem, auto.final)
    assert p["compliance_frequency_Hz"] == pytest.approx(MODE_HZ, rel=0.05)
    assert "load_dependent_friction" in auto.final.effects


def test_refined_raw_nrmse_within_twice_the_noise_floor(auto):
    fb = auto.fullband
    assert fb.ok and fb.accepted, fb.message
    inv, ref = fb.scores["inverse_model"], fb.scores["simulator_refined"]
    assert ref["ratio_raw"] < 2.0, ref  # the target (measured 1.38)
    assert ref["ratio_in_band"] < 2.0, ref
    assert inv["ratio_raw"] > 2.5  # the rigid inverse model cannot predict the ringing
    assert ref["nrmse_raw"] < 0.5 * inv["nrmse_raw"]
    assert ref["floor_raw"] == pytest.approx(0.01, rel=0.2)  # 1 % force noise


def test_refined_contact_and_base_match_the_truth(auto):
    fb = auto.fullband
    r = fb.refined
    assert r["screw.axial_stiffness_N_m"] == pytest.approx(K_S, rel=0.02)
    assert r["screw.axial_damping_Ns_m"] == pytest.approx(C_S, rel=0.05)
    assert r["tid.inertance_kg"] == pytest.approx(B, rel=0.01)
    assert r["effects.load_friction_coefficient"] == pytest.approx(MU, rel=0.05)
    # the loop's stand-in for the contact's dynamics is not worth its BIC in the simulator
    assert "stribeck_friction" in fb.effects_removed and r["effects.stribeck_torque_Nm"] == 0.0
    assert fb.relative_std["screw.axial_stiffness_N_m"] < 0.01


def test_a_solver_failure_is_a_status_not_numbers(auto):
    # a contact 1e6 x stiffer: its 80 kHz mode exhausts the solve's max_steps at the start
    fb = refine(auto, start={"screw.axial_stiffness_N_m": 1e14})
    assert fb.status == "failed" and not fb.ok
    assert fb.after is None and fb.refined == {} and fb.scores == {}
    assert "max_steps" in fb.message
    assert fb.failed_trials and fb.failed_trials[0]["records"][0]["cause"] == "max_steps reached"


def test_sampled_motion_is_consistent():
    dt, f = 2e-3, 2.0
    t = np.arange(2000) * dt
    z = 0.01 * np.sin(2 * np.pi * f * t)
    m = SampledMotion(*[jnp.asarray(x) for x in filtered_derivatives(z, dt, 20.0, 4)], jnp.asarray(dt))
    tq = jnp.asarray(np.linspace(0.5, 3.5, 41) + 0.3 * dt)
    w = 2 * np.pi * f
    pos = np.asarray(jax.vmap(m.position)(tq))
    vel = np.asarray(jax.vmap(m.velocity)(tq))
    acc = np.asarray(jax.vmap(m.acceleration)(tq))
    assert np.max(np.abs(pos - 0.01 * np.sin(w * tq))) < 1e-8
    assert np.max(np.abs(vel - 0.01 * w * np.cos(w * tq))) < 1e-6
    assert np.max(np.abs(acc + 0.01 * w * w * np.sin(w * tq))) < 1e-3 * 0.01 * w * w


def test_settings_keys(tmp_path):
    path = tmp_path / "identify.toml"
    path.write_text("[preprocess]\ncutoff_Hz = 0.0\n[fullband]\nfullband_refine = false\n")
    s = load_settings(path)
    assert s.cutoff_Hz == 0.0 and s.fullband_refine is False
    assert Settings().cutoff_Hz == 50.0 and Settings().fullband_refine is True
