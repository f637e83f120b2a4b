"""The camera over the bridge, on loopback in real time: a deployable pilot flies
``icarus sim-server --no-pose --camera render`` (in-process, its own thread) on the frames
and the IMU alone; measured: the latency budget frame capture -> first command on the
frame (p50 / p99, and its parts), the frame loss, the frames sent and detected, whether
the race completed.

    python benchmarks/bridge_camera.py --flights 3 --out benchmarks/results/bridge-camera.json

Each flight is one race (``icarus fly`` as a function), on ports free at the time. Figures
depend on the machine's load: the simulator renders each frame on the CPU (MuJoCo EGL,
llvmpipe where there is no GPU).
"""

from __future__ import annotations

import argparse
import json
import socket
import threading
from pathlib import Path

import numpy as np


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_flight(policy: str, track: str, episode_time: float, seed: int) -> dict:
    from icarus.bridge.runner import fly
    from icarus.bridge.server import ServerConfig, SimServer

    client, camera = free_port(), free_port()
    server = SimServer(ServerConfig(track=track, port=0, client_port=client,
                                    camera_port=camera, camera="render", pose=False,
                                    seed=seed, duration=episode_time + 15.0))
    thread = threading.Thread(target=server.serve)
    thread.start()
    try:
        report = fly(f"udp:127.0.0.1:{server.address[1]}", policy, track, seed=seed,
                     episode_time=episode_time, say=lambda line: None, backend_options={
                         "listen": f"udp:127.0.0.1:{client}",
                         "camera_listen": f"udp:127.0.0.1:{camera}"})
    finally:
        server.stop()
        thread.join()
    cam = report["camera"]
    render = server.camera.render_seconds if server.camera is not None else []
    return {
        "seed": seed,
        "completed": report["completed"],
        "outcome": report["outcome"],
        "gates_passed_peer": report["gates_passed_peer"],
        "lap_time": report["lap_time"],
        "steps": report["steps"],
        "deadline_misses": report["deadline_misses"],
        "frames_sent": server.frame_id,
        "frames_skipped_at_source": server.camera.skipped if server.camera else 0,
        "render_ms_p50": float(np.median(render) * 1e3) if render else None,
        "camera": cam,
    }


def main() -> None:
    from icarus.bench import provenance

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="straight-3-deployable")
    parser.add_argument("--track", default="straight-3")
    parser.add_argument("--flights", type=int, default=3)
    parser.add_argument("--episode-time", type=float, default=4.0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/bridge-camera.json"))
    args = parser.parse_args()
    import shlex
    import sys

    command = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    flights = [one_flight(args.policy, args.track, args.episode_time, seed)
               for seed in range(args.flights)]
    latency = [f["camera"]["capture_to_command_ms"] for f in flights]
    detected = sum(f["camera"]["frames_detected"] for f in flights)
    span = sum(f["camera"]["frames_in_span"] for f in flights)
    sent = sum(f["frames_sent"] for f in flights)
    result = {
        **provenance(command),  # command, commit, clean
        "policy": args.policy,
        "track": args.track,
        "episode_time": args.episode_time,
        "summary": {
            "flights": len(flights),
            "completed": sum(bool(f["completed"]) for f in flights),
            # the median over flights of each flight's p50 and p99
            "capture_to_command_p50_ms": float(np.median([x["p50"] for x in latency])),
            "capture_to_command_p99_ms": float(np.median([x["p99"] for x in latency])),
            "frame_loss": 1.0 - detected / span if span else None,
            "frames_detected": detected,
            "frames_sent": sent,
            "render_ms_p50": float(np.median([f["render_ms_p50"] for f in flights
                                              if f["render_ms_p50"] is not None])),
        },
        "flights": flights,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["summary"], indent=2))


if __name__ == "__main__":
    main()
