"""`make serve`: one local Prefect server (SQLite, loopback only) and one process worker.

A single long-lived server avoids the ephemeral-server trap (every worker process starting
its own server on one SQLite file). A server already answering on the port is reused.
Credentials come from the environment only: PREFECT_SERVER_API_AUTH_STRING for the
server ("user:password"); the worker and CLI send PREFECT_API_AUTH_STRING.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

HOST = "127.0.0.1"  # loopback: put a reverse proxy with TLS in front to share it
POOL = "ghost-process"
STARTUP_S = 120.0


def _healthy(api_url: str) -> bool:
    try:
        with urllib.request.urlopen(f"{api_url}/health", timeout=2) as response:
            return response.status == 200
    except OSError:
        return False


def _prefect(*args: str) -> list[str]:
    """The prefect CLI of this interpreter's environment."""
    local = Path(sys.executable).with_name("prefect")
    return [str(local) if local.exists() else "prefect", *args]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m flows.serve", description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, default=4200)
    parser.add_argument(
        "--pool", default=POOL, help="process work pool the worker serves (default %(default)s)"
    )
    parser.add_argument("--home", default="./data/prefect", help="PREFECT_HOME: SQLite database and results")
    parser.add_argument("--deploy", action="store_true", help="also register prefect.yaml's deployments")
    args = parser.parse_args(argv)
    # Stop cleanly on Ctrl-C and on `kill`, even when started from a shell that ignores SIGINT.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))

    api_url = f"http://{HOST}:{args.port}/api"
    env = os.environ | {
        "PREFECT_HOME": str(Path(args.home).resolve()),
        "PREFECT_API_URL": api_url,
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "GHOST_REPO": os.environ.get("GHOST_REPO", str(Path.cwd().resolve())),
    }
    if env.get("PREFECT_SERVER_API_AUTH_STRING") and not env.get("PREFECT_API_AUTH_STRING"):
        env["PREFECT_API_AUTH_STRING"] = env["PREFECT_SERVER_API_AUTH_STRING"]  # our own worker
    Path(env["PREFECT_HOME"]).mkdir(parents=True, exist_ok=True)
    children: list[subprocess.Popen] = []
    try:
        if _healthy(api_url):
            print(f"reusing the Prefect server at {api_url}")
        else:
            children.append(
                subprocess.Popen(
                    _prefect("server", "start", "--host", HOST, "--port", str(args.port)), env=env
                )
            )
            deadline = time.monotonic() + STARTUP_S
            while not _healthy(api_url):
                if children[0].poll() is not None or time.monotonic() > deadline:
                    print(f"ghost: the Prefect server did not come up on {api_url}", file=sys.stderr)
                    return 1
                time.sleep(1)
        subprocess.run(
            _prefect("work-pool", "create", args.pool, "--type", "process", "--overwrite"),
            env=env,
            check=True,
        )
        if args.deploy:
            subprocess.run(_prefect("--no-prompt", "deploy", "--all"), env=env, check=True)
        print(f"UI: http://{HOST}:{args.port}  (export PREFECT_API_URL={api_url} to run flows against it)")
        children.append(subprocess.Popen(_prefect("worker", "start", "--pool", args.pool), env=env))
        return children[-1].wait()
    except (KeyboardInterrupt, SystemExit):
        return 0
    finally:
        for child in reversed(children):
            child.terminate()
        for child in children:
            try:
                child.wait(timeout=20)
            except subprocess.TimeoutExpired:
                child.kill()


if __name__ == "__main__":
    sys.exit(main())
