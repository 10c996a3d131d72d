"""The bring-up journey on real PX4 v1.16.0 SITL with a plant that differs from the vehicle file: the
bridge simulates a vehicle 5 % heavier with a 3 % weaker thrust coefficient (kt/m 7.6 % low) while PX4
flies the configuration generated from the nominal file. The first report shows the disagreement, its
fit (at the weighed mass, `--mass-kg`) gives a vehicle file, and the configuration generated from that
file flies a second time with the model agreeing: hover thrust error under 1 %, hover tilt error and
specific-force z residual smaller than the first flight's. Between the flights PX4 is power-cycled
(`sitl reboot`), as on the bench. Skips where ../shared/px4-sitl is absent.

Neither hover test overrides the parameter gate: the parameter gate names the Pixhawk-only PWM rows the SITL target
lacks apart, as `params push` does, and compares the rest."""
from __future__ import annotations

import csv
import json
import signal
import socket
import subprocess

import pytest

from harness import process
from harness.paths import CLI, PX4_DIR, REPO, env
from harness.process import READY_TIMEOUT_S
from harness.px4_harness import PX4_TIMEOUT, needs_px4

pytestmark = [PX4_TIMEOUT, needs_px4, pytest.mark.px4]

NOMINAL_MASS_KG, PLANT_MASS_KG = 0.739, 0.776
NOMINAL_KT, PLANT_KT = "1.591e-6", "1.5433e-6"  # as the vehicle file spells them
PARAMS = "px4_params/abara-single-tilt-tricopter-tuned.params"


def _cli(tmp, *args, ok=(0,)):
    p = subprocess.run(CLI + list(args), cwd=tmp, env=env(), capture_output=True, text=True, timeout=600)
    if p.returncode not in ok:
        said = ""
        if args[0] == "hover-test":  # what PX4 said, for a refusal or an abort
            ev = tmp / args[args.index("--out") + 1] / "events.jsonl"
            if ev.exists():
                said = "\n".join(ln for ln in ev.read_text().splitlines() if '"statustext"' in ln)[-3000:]
        raise AssertionError(f"{' '.join(args)}: exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}\n{said}")
    return p


def _agreement(report_json):
    d = json.loads(report_json.read_text())["sections"]
    return (d["hover"]["numbers"]["thrust_error_rel"], d["hover"]["numbers"]["alpha_error_rad"],
            d["residuals"]["numbers"]["sf_z_mean"], d["ident"]["numbers"]["kt_over_m_scale"])


def test_the_fitted_file_flies_with_the_model_agreeing(tmp_path, loop_instance):
    text = (REPO / "tricopter_gcs" / "vehicles" / "paper.toml").read_text()
    (tmp_path / "nominal.toml").write_text(text)
    plant = text.replace(f"mass_kg = {NOMINAL_MASS_KG} ", f"mass_kg = {PLANT_MASS_KG} ").replace(
        f"thrust_coeff_n_per_rad2_s2 = {NOMINAL_KT} ", f"thrust_coeff_n_per_rad2_s2 = {PLANT_KT} ")
    assert plant.count(f"mass_kg = {PLANT_MASS_KG} ") == 1 and plant.count(PLANT_KT) == 1
    (tmp_path / "plant.toml").write_text(plant)
    _cli(tmp_path, "generate", "--vehicle", "nominal.toml", "--out", "config", "--no-sim")
    n = str(loop_instance)
    err = tmp_path / "sitl-up.err"
    with open(err, "w") as fh:
        up = process.start(CLI + ["sitl", "up", "--autopilot", "px4", "--px4-dir", str(PX4_DIR), "--instance", n,
                                  "--vehicle", "plant.toml", "--px4-params", f"config/{PARAMS}",
                                  "--rootfs", str(tmp_path / "rootfs")],
                           cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=fh)
    try:
        process.wait_ready_line(up, lambda: err.read_text(errors="replace"), READY_TIMEOUT_S)
        _cli(tmp_path, "hover-test", "paper", "--instance", n, "--params", f"config/{PARAMS}", "--out", "flight1")
        # the nominal file's checks fail on this plant (exit 1), and the fit is written
        _cli(tmp_path, "report", "flight1/flight.ulg", "--vehicle", "nominal.toml", "--mass-kg", str(PLANT_MASS_KG),
             "--fit-vehicle", "fitted.toml", "--out", "report1", ok=(0, 1))
        _cli(tmp_path, "generate", "--vehicle", "fitted.toml", "--out", "config2", "--no-sim")
        _cli(tmp_path, "params", "push", f"config2/{PARAMS}", "--instance", n)
        # power-cycle between the flights, as a Pixhawk user unplugs the battery: PX4 v1.16.0 may refuse a
        # second arming in one boot after a flow-only touchdown (EKF2's race, docs/px4-findings.md)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ground_tool:  # a ground tool on 14550+N
            ground_tool.bind(("127.0.0.1", 14550 + loop_instance))
            refused = _cli(tmp_path, "sitl", "reboot", "--instance", n, ok=(2,))
        assert "UDP port" in refused.stderr and "nothing was changed" in refused.stderr
        rb = _cli(tmp_path, "sitl", "reboot", "--instance", n, "--json")
        assert json.loads(rb.stdout)["boots"] == 3  # configuration boot, flight boot, the power cycle
        assert json.loads(rb.stdout)["verify_push"]["status"] == "nothing_to_do"  # it came up on what was stored
        _cli(tmp_path, "hover-test", "paper", "--instance", n, "--params", f"config2/{PARAMS}", "--out", "flight2")
    finally:
        process.stop(up, signal.SIGINT, 60.0, read=False)
    _cli(tmp_path, "report", "flight2/flight.ulg", "--vehicle", "fitted.toml", "--out", "report2", ok=(0, 1))
    thrust1, tilt1, sfz1, ktm1 = _agreement(tmp_path / "report1" / "flight.report.json")
    thrust2, tilt2, sfz2, ktm2 = _agreement(tmp_path / "report2" / "flight.report.json")
    print(f"flight 1 (nominal file): thrust error {thrust1:+.4f}, tilt error {tilt1:+.5f} rad, sf_z mean "
          f"{sfz1:+.4f} m/s^2, kt/m {ktm1:.4f}; flight 2 (fitted): {thrust2:+.4f}, {tilt2:+.5f} rad, {sfz2:+.4f} m/s^2, "
          f"kt/m {ktm2:.4f}")
    perturbation = (float(PLANT_KT) / PLANT_MASS_KG) / (float(NOMINAL_KT) / NOMINAL_MASS_KG)  # 0.924
    assert abs(ktm1 - perturbation) < 0.01  # the first report measures the plant
    assert abs(thrust1) > 0.05  # about the size of the perturbation (7.6 % in kt/m)
    assert abs(thrust2) < 0.01
    assert abs(tilt2) < abs(tilt1)
    assert abs(sfz2) < abs(sfz1)
    fitted = (tmp_path / "fitted.toml").read_text()
    assert f"mass_kg = {PLANT_MASS_KG}  # fitted" in fitted
    for flight in ("flight1", "flight2"):
        d = json.loads((tmp_path / flight / "results.json").read_text())
        assert d["status"] == "passed", (flight, d["message"])
        # the gate compared for real (no override flag): SITL lacks the file's hardware PWM output rows, which
        # are named apart as params push names them, and every other value is equal
        gate = {g["gate"]: g for g in d["gates"]}["parameters"]
        assert gate["passed"] and gate["detail"].startswith("vehicle parameters equal"), gate["detail"]
        assert "not on this vehicle" in gate["detail"] and "PWM_MAIN_DIS1" in gate["detail"], gate["detail"]
        assert d["vehicle"]["system_id"] == loop_instance + 1  # PX4 SITL instance N is system N+1
        assert d["log"]["ok"] and d["log"]["size_verified"]
    # the bridge's ground truth of each flight boot (renamed into place when its session ended): landed, disarmed
    truths = sorted((tmp_path / "rootfs" / "groundtruth").glob("*.csv"))
    assert len(truths) == 2, truths  # the flight boot and the one after the power cycle
    for path in truths:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert float(rows[-1]["armed"]) == 0 and float(rows[-1]["landed"]) == 1, (path, rows[-1])
        assert max(float(r["armed"]) for r in rows) == 1  # each boot flew
