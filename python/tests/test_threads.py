"""The GIL is released during solves, and Ctrl-C stops a prediction between its solves."""

import subprocess
import sys
import textwrap
import threading
import time

import lafield
from conftest import FIXTURES


def test_gil_released_during_predict():
    a = lafield.Assembly.read(FIXTURES / "jammed-z6-2000")
    ticks = []
    done = threading.Event()

    def solve():
        lafield.predict(a, kt_kn=0.8, shells=(1, 2, 3))
        done.set()

    t = threading.Thread(target=solve)
    t.start()
    while not done.is_set():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    t.join()
    # With the GIL held for the whole solve the main thread would tick only before and after it.
    assert len(ticks) > 50


def test_ctrl_c_between_shells():
    # The child restores Python's own SIGINT handler: a shell starts background jobs with SIGINT
    # ignored, and Python then keeps it ignored, so Ctrl-C would never reach the prediction.
    script = textwrap.dedent(f"""
        import os, signal, threading, time, lafield
        signal.signal(signal.SIGINT, signal.default_int_handler)
        a = lafield.Assembly.read({str(FIXTURES / "jammed-z6-2000")!r})
        threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        t0 = time.perf_counter()
        try:
            lafield.predict(a, kt_kn=0.8, shells=(1, 2, 3, 4, 5, 6))
            print("COMPLETED", time.perf_counter() - t0)
        except KeyboardInterrupt:
            print("INTERRUPTED", time.perf_counter() - t0)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("INTERRUPTED"), out.stdout
