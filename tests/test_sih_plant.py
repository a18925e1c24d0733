"""The SIH preset as PX4 SIH has it (issue 26): PX4's second-order gyro low-pass
(LowPassFilter2p, ``PlantConfig.gyro_filter_order`` 2) and SIH_KDW's angular damping
(``PlantConfig.angular_damping``), in the numpy plant and in the limit-cycle row's model (the
compiled kernel against the numpy plant on the preset: tests/test_sim_kernel.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from designer.analysis.limit_cycle import axes_of, gyro_noise_gain, responses
from designer.design import default_design
from designer.sim.plants import PlantConfig, RigidBodyPlant, gyro_filter
from designer.sim.run import SIH_PLANT

D = default_design()


@pytest.mark.parametrize("rate_hz", [250.0, 400.0, 1000.0])
def test_the_biquad_is_the_butterworth_of_the_bilinear_transform(rate_hz: float) -> None:
    """Order 2: the second-order Butterworth at 40 Hz by the prewarped bilinear transform
    (scipy's design, independent of ours); unit gain at DC, -3 dB at the cutoff; a cutoff at
    or above Nyquist disables it (a pass-through), as PX4 does; order 1 unchanged."""
    h = 1.0 / rate_hz
    b0, b1, b2, a1, a2 = gyro_filter(SIH_PLANT, h)
    b, a = signal.butter(2, 40.0, fs=rate_hz)
    np.testing.assert_allclose([b0, b1, b2], b, rtol=1e-12)
    np.testing.assert_allclose([1.0, a1, a2], a, rtol=1e-12, atol=1e-15)
    _, hz = signal.freqz([b0, b1, b2], [1.0, a1, a2], worN=[0.0, 40.0], fs=rate_hz)
    assert abs(hz[0]) == pytest.approx(1.0) and abs(hz[1]) == pytest.approx(2 ** -0.5)
    assert gyro_filter(SIH_PLANT.with_(gyro_cutoff_hz=0.5 * rate_hz), h) == (1, 0, 0, 0, 0)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 40.0 * h)
    assert gyro_filter(PlantConfig(), h) == (alpha, 0.0, 0.0, alpha - 1.0, 0.0)
    with pytest.raises(ValueError, match="gyro_filter_order"):
        gyro_filter(PlantConfig(gyro_filter_order=3), h)


def test_the_preset_is_sih_s() -> None:
    """PX4 SIH's parameters (sih_params.c, sih.cpp): SIH_KDW 0.025 N m s/rad on every axis,
    the gyro through LowPassFilter2p at IMU_GYRO_CUTOFF 40 Hz; the other presets first order,
    undamped."""
    assert SIH_PLANT.gyro_filter_order == 2 and SIH_PLANT.gyro_cutoff_hz == 40.0
    assert SIH_PLANT.angular_damping == 0.025
    assert PlantConfig().gyro_filter_order == 1 and PlantConfig().angular_damping == 0.0


def test_the_plant_filters_the_gyro_through_the_biquad() -> None:
    """At rest, the measured rate is the gyro noise through the biquad (scipy's lfilter of
    the same draws)."""
    cfg = SIH_PLANT.with_(att_noise=0.0)
    plant = RigidBodyPlant(D, cfg, 2, np.random.default_rng(3), np.zeros(3))
    got = np.array([plant.measure().omega for _ in range(400)])
    draws = np.random.default_rng(3).standard_normal((400, 2, 3)) * np.array(cfg.gyro_noise)
    b0, b1, b2, a1, a2 = gyro_filter(cfg, D.dt)
    want = signal.lfilter([b0, b1, b2], [1.0, a1, a2], draws, axis=0)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)


def test_angular_damping_decays_a_free_spin() -> None:
    """No torque, a spin about one axis: J w' = -kdw w, w(t) = w0 exp(-kdw t / J)."""
    cfg = SIH_PLANT.with_(allocation=False, gyro_noise=0.0, att_noise=0.0)
    for axis in range(3):
        w0 = np.zeros((1, 3))
        w0[0, axis] = 2.0
        plant = RigidBodyPlant(D, cfg, 1, np.random.default_rng(0), np.zeros(3), omega0=w0)
        k = int(round(1.0 / D.dt))
        for _ in range(k):
            plant.advance(np.zeros((1, 3)))
        want = 2.0 * math.exp(-0.025 * k * D.dt / D.vehicle.inertia[axis])
        assert plant.omega[0, axis] == pytest.approx(want, rel=1e-9)


def test_the_limit_cycle_model_filters_as_the_plant() -> None:
    """The row's loop model on the preset: its gyro path is the plant's biquad (the rate per
    unit gyro noise, loop opened, is the biquad's frequency response) and the noise it passes
    is the biquad's (the root of its impulse response's squares)."""
    ax = axes_of(D, SIH_PLANT)[0]
    assert not ax.rate_obs and ax.kdw == 0.025
    f = np.array([1.0, 10.0, 40.0, 100.0])
    rate = responses(ax, (None, None, 0.0, 0.0, 0.0), f, column=1)[1]
    b0, b1, b2, a1, a2 = gyro_filter(SIH_PLANT, D.dt)
    _, want = signal.freqz([b0, b1, b2], [1.0, a1, a2], worN=f, fs=1.0 / D.dt)
    np.testing.assert_allclose(rate, want, rtol=1e-9)
    _, (imp,) = signal.dimpulse(([b0, b1, b2], [1.0, a1, a2], D.dt), n=2000)
    assert gyro_noise_gain(ax) == pytest.approx(math.sqrt(np.sum(imp ** 2)), rel=1e-9)
