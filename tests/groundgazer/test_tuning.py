"""``tune_process``: one BLAS thread in a localizing process and the processes it starts
(idle OpenBLAS threads spun on every other core, doubling a localizer's CPU), unless the
user chose a thread count."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

from groundgazer.tuning import BLAS_THREAD_VARIABLES

PROBE = textwrap.dedent(
    """
    import json, multiprocessing, os, sys
    import numpy  # (loaded before the tuning, as a caller's imports may have done)
    from threadpoolctl import threadpool_info
    from groundgazer.tuning import tune_process

    def blas_threads():
        return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    if __name__ == "__main__":
        before = blas_threads()
        tune_process()
        with multiprocessing.get_context("spawn").Pool(1) as pool:
            child = pool.apply(blas_threads)
        print(json.dumps({"before": before, "after": blas_threads(), "child": child}))
    """
)


def probe(env: dict[str, str]) -> dict[str, int]:
    script = os.path.join(os.getcwd(), "tune_probe.py")
    with open(script, "w") as f:
        f.write(PROBE)
    try:
        out = subprocess.run(
            [sys.executable, script], env=env, capture_output=True, text=True, timeout=120
        )
    finally:
        os.remove(script)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    env["PYTHONPATH"] = os.pathsep.join(sys.path)
    return env


def test_a_tuned_process_and_its_children_use_one_blas_thread(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    threads = probe(clean_env())
    assert threads["after"] == 1 and threads["child"] == 1, threads


def test_a_thread_count_the_user_set_is_kept(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    threads = probe({**clean_env(), "OPENBLAS_NUM_THREADS": "2"})
    assert threads == {"before": 2, "after": 2, "child": 2}, threads
