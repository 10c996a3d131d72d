"""px4.output_map (the library's reading of PX4 actuator set-points) agrees with the bridge's ActuatorMap,
which flies them: tilt for every servo command, rotor speed for every thrust set-point after PX4's
THR_MDL_FAC conversion, the channels from PWM_MAIN_FUNCn; for the generated parameters and a TD = 90 variant."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.actuators import ActuatorMap, ActuatorMapConfig
from tricopter_gcs.io import load_vehicle, read_text
from tricopter_gcs.px4.allocation import thrust_to_motor_command
from tricopter_gcs.px4.output_map import output_map_from_params
from tricopter_gcs.px4.param_file import parse_param_text
from harness.paths import GENERATED_PARAMS



def _params(td: int | None = None, fac: float | None = None) -> dict:
    ps, _ = parse_param_text(read_text(GENERATED_PARAMS))
    d = {k: p.value for k, p in ps.items()}
    if td is not None:
        d["CA_SV_TL0_TD"] = td
    if fac is not None:
        d["THR_MDL_FAC"] = fac
    return d


@pytest.mark.parametrize("td,fac", [(None, None), (90, None), (270, 0.0), (90, 0.4)])
def test_output_map_matches_the_bridge(td, fac):
    v = load_vehicle()
    params = _params(td, fac)
    om = output_map_from_params(params)
    am = ActuatorMap(v, ActuatorMapConfig.from_px4_params(params))
    assert om.servo_channel == am.config.servo_channel
    assert om.motor_channels == am.config.motor_channels
    for s in np.linspace(-1, 1, 41):
        assert float(om.tilt_rad(np.array([s]))[0]) == pytest.approx(am.tilt(float(s)), abs=1e-12)
    f = om.thr_mdl_fac
    for u in np.linspace(0.01, 1.0, 50):  # PX4: thrust set-point u -> ESC command m -> the bridge's motor
        m = thrust_to_motor_command(float(u), f)
        assert float(om.rotor_speed(np.array([u]), v.omega_max_rad_s)[0]) == pytest.approx(am.motor_speed(m), rel=1e-9)
        assert float(om.esc_to_thrust(np.array([m]))[0]) == pytest.approx(u, rel=1e-9)
    # the inverse used by the hover trim
    assert float(om.tilt_rad(np.array([om.servo_command(0.271)]))[0]) == pytest.approx(0.271, abs=1e-12)
