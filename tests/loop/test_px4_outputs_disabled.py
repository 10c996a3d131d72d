"""After a push of the generated configuration no MAIN output keeps a function the generated file does not
give it: the outputs it does not use are disabled (PWM_MAIN_FUNCn = 0). On real PX4 v1.16 SITL, starting from
a vehicle whose outputs are mapped as the stock tricopter's (tilt servo on MAIN4, a fourth motor function on
MAIN6), through `tricopter-gcs params push`; the pure part on the generated parameters."""
from __future__ import annotations

import subprocess

import pytest

from harness.paths import CLI, GENERATED_PARAMS, PX4_DIR, env
from harness.px4_harness import PX4_TIMEOUT, needs_px4
from tricopter_gcs.px4.airframe import MAIN_OUTPUTS, OutputOptions, output_params
from tricopter_gcs.px4.param_file import parse_param_text

FUNC = [f"PWM_MAIN_FUNC{ch}" for ch in range(1, MAIN_OUTPUTS + 1)]


@pytest.mark.parametrize("motors,servo", [((1, 2, 3), 5), ((1, 2, 3), 4), ((2, 4, 6), 8), ((8, 7, 1), 3)])
def test_every_main_output_has_one_function_and_the_rest_are_disabled(motors, servo):
    p = output_params(OutputOptions(motor_outputs=motors, servo_output=servo))
    funcs = {ch: p[f"PWM_MAIN_FUNC{ch}"] for ch in range(1, MAIN_OUTPUTS + 1)}
    assert {ch: funcs[ch] for ch in motors} == {motors[0]: 101, motors[1]: 102, motors[2]: 103}
    assert funcs[servo] == 201
    assert all(f == 0 for ch, f in funcs.items() if ch not in (*motors, servo))
    # PWM limits only where something is driven
    assert {int(k[len("PWM_MAIN_MIN"):]) for k in p if k.startswith("PWM_MAIN_MIN")} == {*motors, servo}


def test_the_committed_file_maps_each_output_once():
    ps, _ = parse_param_text(GENERATED_PARAMS.read_text(), GENERATED_PARAMS.name)
    funcs = [int(ps[n].value) for n in FUNC]
    assert sorted(f for f in funcs if f) == [101, 102, 103, 201] and funcs.count(0) == MAIN_OUTPUTS - 4


def _pull_funcs(url: str) -> dict[str, int]:
    from tricopter_gcs.link.connection import open_link
    from tricopter_gcs.link.param_pull import pull

    with open_link(url, heartbeat_timeout_s=30) as link:
        got = pull(link).params
    return {n: int(got[n].value) for n in FUNC if n in got}


@needs_px4
@PX4_TIMEOUT
@pytest.mark.px4
def test_px4_push_disables_the_outputs_the_stock_mapping_left(tmp_path, loop_instance):
    from sitl_bridge.px4_process import find_px4_build
    from sitl_bridge.px4_loop import Px4Loop, Px4LoopConfig

    generated, _ = parse_param_text(GENERATED_PARAMS.read_text(), GENERATED_PARAMS.name)
    # the vehicle before: the generated configuration with the stock tricopter's output functions on top
    # (yaw servo on MAIN4, Motor4 on MAIN6), as a Pixhawk set up in QGC for airframe 14001 has them
    stock = GENERATED_PARAMS.read_text().replace("PWM_MAIN_FUNC4\t0\t", "PWM_MAIN_FUNC4\t201\t")
    stock = stock.replace("PWM_MAIN_FUNC6\t0\t", "PWM_MAIN_FUNC6\t104\t")
    assert stock.count("\t201\t") == 2
    before = tmp_path / "stock-outputs.params"
    before.write_text(stock)
    loop = Px4Loop(Px4LoopConfig(build=find_px4_build(PX4_DIR), rootfs=tmp_path / "rootfs", instance=loop_instance,
                                 speed="max", px4_params=str(before)))
    try:
        loop.start()
        url = loop.report["gcs_url"]
        had = _pull_funcs(url)
        assert had["PWM_MAIN_FUNC4"] == 201 and had["PWM_MAIN_FUNC5"] == 201 and had["PWM_MAIN_FUNC6"] == 104
        # the backup goes to tmp_path: beside the committed file it would land in the repository
        p = subprocess.run([*CLI, "params", "push", str(GENERATED_PARAMS), "--url", url, "--backup-dir", str(tmp_path)],
                           capture_output=True, text=True, timeout=300, env=env(), cwd=tmp_path)
        assert p.returncode == 0, (p.stdout[-1500:], p.stderr[-1500:])
        now = _pull_funcs(url)
        assert now == {n: int(generated[n].value) for n in FUNC}, now
        assert list(now.values()).count(201) == 1 and 104 not in now.values()
    finally:
        loop.stop()
