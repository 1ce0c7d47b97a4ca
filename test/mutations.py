"""Does the quick tier (``make check``) catch real bugs? Plant one at a time and see.

    python test/mutations.py                 # every mutation, the quick tier's tests
    python test/mutations.py --only imu_rate_sign

Each mutation is a one-line change of the kind that slips through review (a flipped sign of
a gain, a lost sign in the Imu mapping, a dropped term of a control law, a delay off by one
sample). For each, the repository's tracked files are copied to a temporary directory, the
line is changed there (the original must occur exactly once), and the quick tier's tests
(``QUICK`` in the Makefile, read from it) run on the copy. The table says which tests failed;
a mutation no test catches is reported as MISSED and the script exits 1.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from checkout import ROOT

#: name -> (file, original text, mutated text, what it breaks)
MUTATIONS = {
    "dmpc_gain_sign": ("dmpc_pitch/core/dmpc.py", "    Kd = (1.0 - ar ** H) / g0",
                       "    Kd = -(1.0 - ar ** H) / g0", "eq. (20): the sign of the DMPC gain Kd"),
    "compensator_gain_sign": ("dmpc_pitch/core/compensator.py", "d=np.array([p.Kp, -p.Kp, -p.Kr * Df])",
                              "d=np.array([-p.Kp, p.Kp, -p.Kr * Df])", "eq. (23): the sign of Kp"),
    "imu_rate_sign": ("dmpc_pitch/core/telemetry.py", "        rate = self._sign * rates[self._axis]",
                      "        rate = rates[self._axis]", "REP-103: Q = -angular_velocity.y lost its sign"),
    "dmpc_drops_model_term": ("dmpc_pitch/core/dmpc.py", "    Kxm1 = Cm1 @ (I - AH) / g0",
                              "    Kxm1 = 0.0 * (Cm1 @ (I - AH)) / g0",
                              "eq. (20): the Kxm1 xm1 term dropped"),
    "compensator_drops_rate_term": ("dmpc_pitch/core/compensator.py", "L=-p.Kr * Cf,", "L=0.0 * Cf,",
                                    "eq. (23): the filtered-rate state term dropped"),
    "actuator_delay_one_sample": ("dmpc_pitch/core/actuator.py",
                                  "TransportDelay(int(round(p.delay_s * 1e9)))",
                                  "TransportDelay(int(round(p.delay_s * 1e9)) + 10_000_000)",
                                  "eq. (12): the fin delay Td one sample (10 ms) too long"),
}


def quick_tests() -> list[str]:
    """The quick tier's test selection, from the Makefile's QUICK variable (one owner)."""
    text = (ROOT / "Makefile").read_text()
    m = re.search(r"^QUICK\s*:?=\s*((?:.*\\\n)*.*)$", text, re.M)
    if not m:
        raise SystemExit("Makefile: no QUICK variable")
    return m.group(1).replace("\\\n", " ").split()


def copy_tree(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    for f in files:
        src = ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)


def run_one(name: str, tests: list[str]) -> tuple[list[str], float]:
    path, old, new, _what = MUTATIONS[name]
    with tempfile.TemporaryDirectory(prefix=f"mutant_{name}_") as tmp:
        tmp = Path(tmp)
        copy_tree(tmp)
        text = (tmp / path).read_text()
        if text.count(old) != 1:
            raise SystemExit(f"{name}: {path} holds {text.count(old)} copies of the line to mutate "
                             "(expected 1): update MUTATIONS")
        (tmp / path).write_text(text.replace(old, new))
        env = dict(os.environ, PYTHONPATH=str(tmp), PYTHONDONTWRITEBYTECODE="1")
        t0 = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf",
                               "-n", "2", "--dist", "loadfile", *tests], cwd=tmp, env=env,
                              capture_output=True, text=True, check=False)
        wall = time.monotonic() - t0
    failed = [ln.split()[1] for ln in done.stdout.splitlines() if ln.startswith("FAILED ")]
    if done.returncode not in (0, 1):
        failed.append(f"(pytest exit {done.returncode}: {done.stdout.strip().splitlines()[-1:]})")
    return failed, wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", choices=sorted(MUTATIONS), help="these mutations only")
    args = ap.parse_args(argv)
    tests = quick_tests()
    missed = 0
    print(f"quick tier: {' '.join(tests)}\n")
    print("| mutation | what it breaks | failed tests (of the quick tier) | s |")
    print("| --- | --- | --- | --- |")
    for name in args.only or MUTATIONS:
        failed, wall = run_one(name, tests)
        missed += not failed
        shown = ", ".join(f"`{f.split('::', 1)[-1]}`" for f in failed[:6])
        more = f" and {len(failed) - 6} more" if len(failed) > 6 else ""
        print(f"| {name} | {MUTATIONS[name][3]} | {len(failed)}: {shown}{more} | {wall:.0f} |"
              if failed else f"| {name} | {MUTATIONS[name][3]} | MISSED | {wall:.0f} |", flush=True)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
