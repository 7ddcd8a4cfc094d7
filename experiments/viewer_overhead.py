"""What `igslam run --viewer` costs: the README's main job without and with the live viewer.

Runs `igslam run --out OUT/plain` and then `igslam run --out OUT/viewer --viewer --port 0`,
back to back, with the same config. During the second run a websocket client stands in for a
browser: it connects as soon as the page is served and receives every update (the server then
encodes and sends everything a browser would get; the browser's own drawing is left out, it
runs on the viewing machine). Prints the wall time of each run, its track-and-map time from
`metrics.json`, the overhead of the viewer on both, and the seconds the run spent in the
viewer's hook (its own report): on a machine shared with other jobs the difference of two
wall times moves with their load, the hook's own time much less.

    python experiments/viewer_overhead.py [--out DIR] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import viser
import websockets


def _receive_all(port: int, stop: threading.Event) -> int:
    """Receive (and count the bytes of) everything the page sends, until `stop` or the end."""

    async def receive() -> int:
        protocol = websockets.Subprotocol(f"viser-v{viser.__version__}")
        total = 0
        async with websockets.connect(
            f"ws://127.0.0.1:{port}", subprotocols=[protocol], max_size=None
        ) as ws:
            while not stop.is_set():
                try:
                    total += len(await asyncio.wait_for(ws.recv(), 1.0))
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    break
        return total

    return asyncio.run(receive())


def run(out: Path, sets: list[str], viewer: bool) -> dict:
    """One `igslam run`; {wall_s, track_map_s, received_bytes, hook_s}."""
    cmd = [sys.executable, "-m", "igslam_jax.cli", "run", "--out", str(out)]
    cmd += [a for s in sets for a in ("--set", s)]
    if viewer:
        cmd += ["--viewer", "--port", "0"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop, received, client, hook = threading.Event(), [0], None, [None]

    def echo_stderr() -> None:
        for line in proc.stderr:
            sys.stderr.write(line)
            found = re.match(r"viewer: (\d+) page updates took ([0-9.]+) s", line)
            if found:
                hook[0] = float(found.group(2))

    errors = threading.Thread(target=echo_stderr, daemon=True)
    errors.start()
    for line in proc.stdout:
        print(line, end="", flush=True)
        found = re.match(r"viewer: http://localhost:(\d+)", line)
        if found and client is None:
            port = int(found.group(1))

            def attach(port=port):
                received[0] = _receive_all(port, stop)

            client = threading.Thread(target=attach, daemon=True)
            client.start()
    code = proc.wait()
    wall = time.perf_counter() - t0
    errors.join(timeout=10)
    stop.set()
    if client is not None:
        client.join(timeout=10)
    if code != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit code {code}")
    seconds = json.loads((out / "metrics.json").read_text())["seconds"]
    return {
        "wall_s": wall,
        "track_map_s": seconds["track_map"],
        "received_bytes": received[0],
        "hook_s": hook[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/viewer_overhead"))
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    plain = run(args.out / "plain", args.sets, viewer=False)
    live = run(args.out / "viewer", args.sets, viewer=True)
    print("| run | wall [s] | track + map [s] | in the viewer's hook [s] | sent to the page [MB] |")
    print("|---|---|---|---|---|")
    for name, r in (("igslam run", plain), ("igslam run --viewer", live)):
        mb, hook = r["received_bytes"] / 1e6, "–" if r["hook_s"] is None else f"{r['hook_s']:.2f}"
        print(f"| `{name}` | {r['wall_s']:.1f} | {r['track_map_s']:.1f} | {hook} | {mb:.1f} |")
    for key in ("wall_s", "track_map_s"):
        extra = 100.0 * (live[key] / plain[key] - 1.0)
        print(f"viewer overhead on {key}: {extra:+.1f} %")
    if live["hook_s"] is not None:
        share = 100.0 * live["hook_s"] / live["wall_s"]
        print(f"time in the viewer's hook: {share:.1f} % of the --viewer run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
