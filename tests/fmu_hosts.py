"""The capsim FMU in real FMI hosts (run by .ci/run in a venv with fmpy and libcosimpy).

usage: python tests/fmu_hosts.py FMU FMU_TRACE [--reloads N] [--threads T]

1. fmpy validate: no problems.
2. fmpy.simulate_fmu with an input table that changes the amplitude mid-run.
3. libcosimpy (libcosim, a second independent host) steps the same scenario.
4. The Rust host (FMU_TRACE, tests/src/bin/fmu-trace.rs) runs it too; the three agree to
   round-off (the FMU rounds communication points to lattice steps, so they must agree
   exactly).
5. N fmpy simulate_fmu runs in one process (fmpy unpacks and loads a fresh copy of the
   library each time), with `threads` = T; reports how many ran.
"""
import argparse
import subprocess
import sys
import time

import numpy as np
import fmpy
from fmpy.validation import validate_fmu

TINY = {"resolution": 6, "length_over_a0": 4.0, "r0_over_R": 0.3, "frequency": 2.0}
NAMES = ["r_over_R", "D12", "x_over_R", "y_over_R", "z_over_R", "volume_error"]


def check(cond, msg):
    if not cond:
        print("FAIL:", msg)
        sys.exit(1)
    print("ok:", msg)


def fmpy_run(fmu):
    # amplitude 1, then 2 from t = 0.05 (a step: fmpy applies the value after the event at
    # the communication point t = 0.05)
    u = np.array([(0.0, 1.0, 2.0), (0.05, 1.0, 2.0), (0.05, 2.0, 2.0), (0.1, 2.0, 2.0)],
                 dtype=[("time", "f8"), ("amplitude", "f8"), ("frequency", "f8")])
    start = {k: v for k, v in TINY.items() if k != "frequency"}
    res = fmpy.simulate_fmu(fmu, fmi_type="CoSimulation", stop_time=0.1, output_interval=0.01,
                            input=u, output=NAMES + ["amplitude"], start_values=start)
    return res


def cosim_run(fmu):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    ex = CosimExecution.from_step_size(step_size=int(1e7))  # 0.01 in nanoseconds
    slave = CosimLocalSlave(fmu_path=fmu, instance_name="capsim")
    idx = ex.add_local_slave(local_slave=slave)
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(slave_index=idx)}
    ex.integer_initial_value(idx, refs["resolution"], TINY["resolution"])
    for k in ("length_over_a0", "r0_over_R", "frequency"):
        ex.real_initial_value(idx, refs[k], TINY[k])
    ex.real_initial_value(idx, refs["amplitude"], 1.0)
    man = CosimManipulator.create_override()
    ex.add_manipulator(manipulator=man)
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    check(ex.step(step_count=5), "libcosim: 5 steps")
    man.slave_real_values(idx, [refs["amplitude"]], [2.0])
    check(ex.step(step_count=5), "libcosim: 5 more steps with amplitude 2")
    vals = obs.last_real_values(slave_index=idx, variable_references=[refs[n] for n in NAMES])
    return dict(zip(NAMES, vals))


def rust_run(trace, fmu):
    out = subprocess.run([trace, fmu], check=True, capture_output=True, text=True).stdout
    return {l.split()[0]: float(l.split()[1]) for l in out.splitlines()}


def reloads(fmu, n, threads):
    t0 = time.time()
    for k in range(n):
        try:
            fmpy.simulate_fmu(fmu, stop_time=0.002, output_interval=0.001,
                              start_values={"resolution": 4, "length_over_a0": 2.0,
                                            "r0_over_R": 0.1, "threads": threads},
                              output=["r_over_R"])
        except Exception as e:  # a failure to load a copy ends the count
            print(f"run {k + 1} failed: {e}")
            return k, time.time() - t0
        if (k + 1) % 100 == 0 or k + 1 > 1000:
            print(f"  {k + 1} runs", flush=True)
    return n, time.time() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("fmu")
    ap.add_argument("trace")
    ap.add_argument("--reloads", type=int, default=1100)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()

    problems = validate_fmu(a.fmu)
    check(problems == [], f"fmpy validate: {problems or 'no problems'}")

    res = fmpy_run(a.fmu)
    check(abs(res["time"][-1] - 0.1) < 1e-12, "fmpy: ran to t = 0.1")
    amp = dict(zip(np.round(res["time"], 6), res["amplitude"]))
    check(amp[0.04] == 1.0 and amp[0.06] == 2.0 and len(res) == 11, f"fmpy: amplitude changed mid-run ({amp})")
    check(all(np.isfinite(res[n]).all() for n in NAMES), "fmpy: outputs finite")
    f = {n: float(res[n][-1]) for n in NAMES}

    c = cosim_run(a.fmu)
    r = rust_run(a.trace, a.fmu)
    for n in NAMES:
        diff = max(abs(f[n] - c[n]), abs(f[n] - r[n]))
        check(diff <= 1e-12 * max(1.0, abs(f[n])),
              f"{n}: fmpy {f[n]!r}, libcosim {c[n]!r}, rust {r[n]!r} (max diff {diff:.1e})")

    if a.reloads > 0:
        done, wall = reloads(a.fmu, a.reloads, a.threads)
        print(f"reloads: {done} of {a.reloads} simulate_fmu runs with threads = {a.threads} "
              f"in one process ({wall:.1f} s, {1e3 * wall / max(done, 1):.1f} ms each)")
        check(done == a.reloads, f"{a.reloads} fmpy runs in one process survive")


if __name__ == "__main__":
    main()
