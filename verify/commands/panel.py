"""`compliance panel`: the live bench panel on localhost, against the simulated bench in real time.

    compliance panel [--port N] [--no-browser] [--controller model|firmware|lockstep] [--seed S]
                     [--speed X] [--enable] [--no-noise]

Serves http://127.0.0.1:N/ (N = 8765 by default; 0 picks a free port) until Ctrl-C.
Never: serves on anything but the loopback, or does the work itself (``verify.panel``).
"""

from __future__ import annotations

import argparse
import sys

from ref.errors import KitError
from verify.commands import check_seed

ORDER = 80


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("panel", help="serve the live bench panel (simulated bench, bit-exact controller) on localhost")
    p.add_argument("--port", type=int, default=8765, help="TCP port on 127.0.0.1 (default 8765; 0 = any free port)")
    p.add_argument("--no-browser", action="store_true", help="do not open a web browser")
    p.add_argument("--controller", choices=("model", "firmware", "lockstep"), default="model",
                   help="the controller in the loop: the bit-exact numba model (default), the host-built C "
                        "firmware through ctypes, or both in lockstep (mismatches counted)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1 = real time)")
    p.add_argument("--enable", action="store_true", help="enable the controller at start (the firmware powers up disabled)")
    p.add_argument("--no-noise", action="store_true", help="no sensor noise")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise KitError("port must be 0..65535", field="--port", value=args.port)
    if not 0.05 <= args.speed <= 20:
        raise KitError("speed must lie in 0.05..20", field="--speed", value=args.speed)
    check_seed(args.seed)
    from verify.panel.bench_sim import BenchSim
    from verify.panel.server import PanelServer

    print("compliance panel: preparing the simulated bench (first run compiles the model, ~10-60 s) ...",
          file=sys.stderr, flush=True)
    bench = BenchSim(controller=args.controller, seed=args.seed, speed=args.speed, noise=not args.no_noise,
                     enable=args.enable)
    bench.run_ticks(1)  # compile and prove the loop before serving
    try:
        server = PanelServer(bench, port=args.port)
    except OSError as exc:
        raise KitError(f"cannot listen on 127.0.0.1:{args.port}: {exc.strerror or exc}", field="--port",
                       value=args.port) from None
    print(f"compliance panel: serving {server.url}  (Ctrl-C stops)", flush=True)
    if not args.no_browser:
        import webbrowser

        try:
            webbrowser.open(server.url)
        except Exception:  # noqa: BLE001 -- no browser is not an error: the URL is printed
            pass
    restore = _stop_on_ctrl_c()
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("compliance panel: stopping", file=sys.stderr)
    finally:
        server.stop()
        restore()
    return 0


def _stop_on_ctrl_c():
    """Make Ctrl-C (SIGINT) and SIGTERM stop the panel whatever the parent process left; returns the undo.

    A process inherits its signal mask and ignored signals: started by a test runner or a non-interactive
    shell it can have SIGINT blocked or ignored, and "Ctrl-C stops" would not hold (seen under pytest-xdist:
    the panel sat in its select loop 15 s after SIGINT). Only the main thread may set handlers."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(signum, frame):
        raise KeyboardInterrupt

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    blocked = signal.pthread_sigmask(signal.SIG_UNBLOCK, old) & set(old)

    def restore() -> None:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if blocked:
            signal.pthread_sigmask(signal.SIG_BLOCK, blocked)
    return restore
