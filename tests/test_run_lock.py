"""``RunLock`` is atomic: processes racing for one run directory never hold it together (fork harness).

The harness runs in a small interpreter that imports only :mod:`training.run_dir` (not the package's torch
modules), so that its 2,000 forks take a few seconds."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROUNDS = 1000
#: imports training.run_dir without running training/__init__.py (which loads torch)
LIGHT_IMPORT = (f"import sys, types; pkg = types.ModuleType('training'); pkg.__path__ = [{str(ROOT / 'training')!r}]; "
                "sys.modules['training'] = pkg; sys.path.insert(0, {tests!r}); import test_run_lock as t; "
                "sys.exit(t.race(sys.argv[1], int(sys.argv[2])))")


def _contender(run_dir, go: int, result: int, release: int) -> None:
    """Child: wait for the start, try the lock, report (1 held / 0 refused), hold it until released."""
    from training.run_dir import RunDirError, RunLock  # imported by race() before forking

    code = 0
    try:
        os.read(go, 1)
        try:
            with RunLock(run_dir):
                os.write(result, b"1")
                os.read(release, 1)
        except RunDirError:
            os.write(result, b"0")
    except BaseException:  # noqa: BLE001: anything else is a failure of the harness
        code = 1
    finally:
        os._exit(code)


def race(root: str, rounds: int) -> int:
    """``rounds`` rounds of two forked processes started together on a directory whose ``run.lock`` is absent,
    empty, or left by a dead owner; prints the rounds without exactly one holder, returns their count."""
    import training.run_dir  # noqa: F401  (once, before the forks)

    root = pathlib.Path(root)
    bad = []
    for k in range(rounds):
        run_dir = root / f"r{k % 3}"
        run_dir.mkdir(exist_ok=True)
        lock = run_dir / "run.lock"
        if k % 3 == 1:
            lock.write_text("")                                # a lock file with no pid yet
        elif k % 3 == 2:
            lock.write_text("999999999")                       # a dead owner's
        go_r, go_w = os.pipe()
        res_r, res_w = os.pipe()
        rel_r, rel_w = os.pipe()
        pids = []
        for _ in range(2):
            pid = os.fork()
            if pid == 0:
                for fd in (go_w, res_r, rel_w):                # so that a dead harness means EOF, not a hang
                    os.close(fd)
                _contender(run_dir, go_r, res_w, rel_r)
            pids.append(pid)
        os.write(go_w, b"gg")
        got = os.read(res_r, 1) + os.read(res_r, 1)
        os.write(rel_w, b"xx")
        codes = [os.waitstatus_to_exitcode(os.waitpid(p, 0)[1]) for p in pids]
        for fd in (go_r, go_w, res_r, res_w, rel_r, rel_w):
            os.close(fd)
        if codes != [0, 0] or sorted(got) != [ord("0"), ord("1")]:
            bad.append((k, got, codes))
    left = [str(p) for p in root.glob("r*/run.lock")]
    print(f"{len(bad)} bad rounds of {rounds}: {bad[:5]}; lock files left: {left}")
    return len(bad) + len(left)


def test_lock_race_never_has_two_holders(tmp_path):
    """1,000 rounds: exactly one of two racing processes holds the lock while the other is refused, and the
    lock file is gone after each round."""
    code = LIGHT_IMPORT.replace("{tests!r}", repr(str(ROOT / "tests")))
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path), str(ROUNDS)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr[-2000:]
    assert f"0 bad rounds of {ROUNDS}" in res.stdout
