"""Torque normalisation from the allocation geometry (designer/geometry.py) and the Actuators
check: PX4's normalised allocator on the SIH quad gives 2.828 / 2.828 / 0.400 N m per unit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from designer.analysis import Verdict
from designer.analysis.actuators import check_actuators
from designer.design import default_design
from designer.geometry import (
    effectiveness,
    hover_torque,
    px4_mix,
    quad_x,
    thrust_to_weight,
    torque_authority,
)
from designer.law import PARAMS, params_vector


def sih_vehicle():
    d = default_design()
    return replace(d.vehicle, mass=1.0, arm_length=0.2 * np.sqrt(2.0),
                   inertia=(0.025, 0.025, 0.030), max_motor_thrust=5.0,
                   yaw_moment_coefficient=0.02, torque_max=(1.2, 1.2, 0.15))


def test_sih_quad_authority_and_hover_torque():
    v = sih_vehicle()
    np.testing.assert_allclose(torque_authority(v), [2.828427, 2.828427, 0.4], rtol=1e-6)
    # hover thrust 1 kg * g / 4 = 2.45 N of 5: the smaller headroom (2.45 N) limits
    np.testing.assert_allclose(hover_torque(v), [1.961, 1.961, 0.1961], rtol=1e-3)
    assert thrust_to_weight(v) == pytest.approx(20.0 / 9.80665)


def test_px4_mix_is_the_normalised_pseudo_inverse():
    rotors = quad_x(sih_vehicle())
    mix = px4_mix(rotors)
    np.testing.assert_allclose(np.abs(mix[:, :2]), 1 / np.sqrt(2.0), rtol=1e-12)
    np.testing.assert_allclose(np.abs(mix[:, 2]), 1.0, rtol=1e-12)
    # a normalised unit on one axis makes torque on that axis only
    tau = effectiveness(rotors)[:3] @ mix[:, :3]
    np.testing.assert_allclose(tau - np.diag(np.diag(tau)), 0.0, atol=1e-12)
    # PX4's normalisation is scale-free: CA_ROTORn_PX/PY = +-1 (the SIH airframe) gives the
    # same motor commands as the physical 0.2 m arms
    unit = replace(sih_vehicle(), arm_length=np.sqrt(2.0), max_motor_thrust=6.5,
                   yaw_moment_coefficient=0.05)
    np.testing.assert_allclose(px4_mix(quad_x(unit))[:, :3], mix[:, :3], rtol=1e-12)


def test_the_core_normalises_by_the_authority_not_the_saturation():
    d = replace(default_design(), vehicle=sih_vehicle())
    pv = params_vector(d)
    o = PARAMS.offset("torque_authority")
    np.testing.assert_allclose(pv[o:o + 3], [2.828427, 2.828427, 0.4], rtol=1e-6)
    o = PARAMS.offset("torque_max")
    assert pv[o:o + 3] == [1.2, 1.2, 0.15]


def test_actuators_check_warns_above_hover_torque_and_fails_above_authority():
    d = replace(default_design(), vehicle=sih_vehicle())
    assert check_actuators(d).verdict is Verdict.PASS
    warn = check_actuators(replace(d, vehicle=replace(d.vehicle, torque_max=(2.5, 2.5, 0.3))))
    assert warn.verdict is Verdict.WARN and "hover torque 1.96" in warn.fix
    fail = check_actuators(replace(d, vehicle=replace(d.vehicle, torque_max=(3.0, 2.5, 0.3))))
    assert fail.verdict is Verdict.FAIL and "vehicle.torque_max[0] (roll)" in fail.fix
    heavy = check_actuators(replace(d, vehicle=replace(d.vehicle, mass=2.2)))
    assert heavy.verdict is Verdict.FAIL and "cannot lift" in heavy.fix
