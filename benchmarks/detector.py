"""The gate-corner detector against the projected ground truth, over rendered frames.

    python benchmarks/detector.py [--frames 1000] [--quality 80] [--seed 0]

Poses come from real flights: the scripted pilot flies split-s, circle-8, gen-seed1,
gen-seed2 and grandprix-17 (MuJoCo, the racer drone, 50 Hz control). From each flight
``--segments`` stretches of consecutive camera frames (30 Hz, the nearest control step) start
at random times; each stretch gets a random attitude offset (roll, pitch, yaw, standard
deviation ``--offset-deg``) and every frame a jitter on top (``--jitter-deg``), so gates are
seen off-centre, cut by the image border and out of view as well as straight ahead. Each
frame is rendered (``icarus.camera.render``), JPEG-compressed at ``--quality`` and decoded, and the
detector's features of gate0 and gate1 (``icarus.camera.detector``) are compared with
``icarus.camera.corner_features`` of the true pose (no noise, no dropout), corner by corner:

- **detected**: the ground truth sees the corner and the detector reports it within
  ``--tolerance`` px; **detection rate** = detected / seen by the ground truth;
- **wrong**: both see it, but the detector's corner is farther (another gate, another corner
  order); **false positive**: the detector reports a corner the ground truth does not see;
- **corner error**: pixel distance of detected corners (mean, median, p95, max).

Three modes: ``jpeg_size`` (JPEG, no prior: the largest opening is the target),
``jpeg_track`` (JPEG, ``GateTracker``: last frame's output as the prior, shifted when the
active gate index advances; restarted at each stretch) and ``clean_size`` (the frame before
JPEG, no prior). A slot for the gate after the last one (the observation repeats the last
gate there) is not scored. Writes benchmarks/results/detector.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TRACKS = ("split-s", "circle-8", "gen-seed1", "gen-seed2", "grandprix-17")


def fly(track_name: str, seed: int) -> dict:
    """Poses (t, position, rpy, course index) of the scripted pilot's flight of a track."""
    import icarus
    from icarus.observation import OBS_LAYOUT
    from icarus.policies.scripted import ScriptedPilot

    env = icarus.make_env("mujoco", track_name, num_envs=1, seed=seed, episode_time=90.0)
    pilot = ScriptedPilot(env.drone)
    obs, _ = env.reset()
    rows = [(0.0, obs[0, OBS_LAYOUT["position"]], obs[0, OBS_LAYOUT["rpy"]], 0)]
    for step in range(int(90.0 * env.config.control_hz)):
        obs, _, term, trunc, info = env.step(pilot(obs))
        if term[0] or trunc[0]:
            break
        rows.append(((step + 1) * env.control_dt, obs[0, OBS_LAYOUT["position"]].copy(),
                     obs[0, OBS_LAYOUT["rpy"]].copy(), int(info["gates_passed"][0])))
    track = env.track
    env.close()
    return {"track": track, "t": np.array([r[0] for r in rows]),
            "position": np.array([r[1] for r in rows], dtype=np.float64),
            "rpy": np.array([r[2] for r in rows], dtype=np.float64),
            "course_index": np.array([r[3] for r in rows]),
            "success": bool(info["success"][0])}


def truth(track, position, rpy, course_index, camera) -> tuple[np.ndarray, np.ndarray, bool]:
    """(2, 4, 3) true features of gate0 and gate1, their gate indices, and whether slot 1
    repeats slot 0 (past the last gate)."""
    from icarus.camera import corner_features
    from icarus.race import lookahead_gates
    from icarus.state import euler_to_quat, quat_to_rotmat

    ahead = lookahead_gates(np.array([course_index]), np.array([track.course_length]),
                            np.array([track.num_gates]), 2)[0]
    rotmat = quat_to_rotmat(euler_to_quat(rpy[None]))[0]
    corners = np.stack([track.gates[g].corners() for g in ahead])  # (2, 4, 3) world
    body = (corners - position) @ rotmat
    return corner_features(body, camera), ahead, bool(ahead[1] == ahead[0])


def score(features: np.ndarray, gt: np.ndarray, camera, tolerance: float,
          scored: np.ndarray) -> dict:
    """Per-corner outcome arrays of (F, 2, 4, 3) features against the truth."""
    seen = (gt[..., 2] > 0.5) & scored[:, :, None]
    reported = (features[..., 2] > 0.5) & scored[:, :, None]
    scale = np.array([camera.cx, camera.cy])
    error = np.linalg.norm((features[..., :2] - gt[..., :2]) * scale, axis=-1)
    detected = seen & reported & (error <= tolerance)
    full = seen.all(axis=-1, keepdims=True) & seen  # corners of gates fully in view
    return {"seen": seen, "reported": reported, "error": error, "detected": detected,
            "full": full}


def summarize(outcome: dict) -> dict:
    """The figures of one mode (and of each slot)."""
    def figures(mask_slot):
        seen = outcome["seen"][:, mask_slot]
        reported = outcome["reported"][:, mask_slot]
        detected = outcome["detected"][:, mask_slot]
        full = outcome["full"][:, mask_slot]
        err = outcome["error"][:, mask_slot][detected]
        wrong = seen & reported & ~detected
        false = reported & ~seen
        return {
            "corners_seen_by_truth": int(seen.sum()),
            "detection_rate": float(detected.sum() / max(seen.sum(), 1)),
            "detection_rate_gates_fully_in_view": float((detected & full).sum()
                                                        / max(full.sum(), 1)),
            "corners_fully_in_view": int(full.sum()),
            "detection_rate_gates_partly_in_view": float((detected & ~full).sum()
                                                         / max((seen & ~full).sum(), 1)),
            "wrong_corners": int(wrong.sum()),
            "false_positive_corners": int(false.sum()),
            "false_positive_rate": float((false.sum() + wrong.sum()) / max(reported.sum(), 1)),
            "corners_reported": int(reported.sum()),
            "error_px_mean": float(err.mean()) if err.size else None,
            "error_px_median": float(np.median(err)) if err.size else None,
            "error_px_p95": float(np.percentile(err, 95)) if err.size else None,
            "error_px_max": float(err.max()) if err.size else None,
        }

    out = figures(slice(None))
    out["gate0"] = figures(slice(0, 1))
    out["gate1"] = figures(slice(1, 2))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--segments", type=int, default=4, help="Stretches per flight.")
    parser.add_argument("--quality", type=int, default=80, help="JPEG quality, 1-100.")
    parser.add_argument("--offset-deg", type=float, default=10.0)
    parser.add_argument("--jitter-deg", type=float, default=2.0)
    parser.add_argument("--tolerance", type=float, default=10.0, help="px")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/detector.json")
    args = parser.parse_args()

    from icarus.camera import CameraConfig
    from icarus.camera.detector import GateDetector, GateTracker, select_gates
    from icarus.camera.render import CourseRenderer, decode_jpeg, encode_jpeg
    from icarus.state import euler_to_quat

    camera = CameraConfig()
    rng = np.random.default_rng(args.seed)
    per_track = args.frames // len(TRACKS)
    per_segment = per_track // args.segments
    modes = ("jpeg_size", "jpeg_track", "clean_size")
    feats = {m: [] for m in modes}
    gts, scored = [], []
    timing = {"render": [], "jpeg_encode": [], "jpeg_decode": [], "find_gates": [],
              "select": []}
    flights = {}
    jpeg_bytes = []
    for name in TRACKS:
        flight = fly(name, args.seed)
        track = flight["track"]
        flights[name] = {"seconds": float(flight["t"][-1]), "success": flight["success"],
                         "gates": track.num_gates}
        renderer = CourseRenderer(track, camera)
        detector = GateDetector(camera)
        span = per_segment / camera.rate_hz
        for _ in range(args.segments):
            start = rng.uniform(0.0, max(flight["t"][-1] - span, 0.0))
            offset = np.radians(rng.normal(0.0, args.offset_deg, 3))
            tracker = GateTracker(detector)
            for k in range(per_segment):
                i = int(np.clip(np.searchsorted(flight["t"], start + k / camera.rate_hz), 0,
                                len(flight["t"]) - 1))
                rpy = flight["rpy"][i] + offset + np.radians(rng.normal(0, args.jitter_deg, 3))
                pos, ci = flight["position"][i], int(flight["course_index"][i])
                gt, ahead, repeat = truth(track, pos, rpy, ci, camera)
                t0 = time.perf_counter()
                image = renderer(pos, euler_to_quat(rpy[None])[0])
                t1 = time.perf_counter()
                data = encode_jpeg(image, args.quality)
                t2 = time.perf_counter()
                decoded = decode_jpeg(data)
                t3 = time.perf_counter()
                found = detector.find(decoded)
                t4 = time.perf_counter()
                feats["jpeg_size"].append(select_gates(found, camera))
                t5 = time.perf_counter()
                feats["jpeg_track"].append(tracker(decoded, ci % track.num_gates))
                feats["clean_size"].append(detector(image))
                for key, a, b in (("render", t0, t1), ("jpeg_encode", t1, t2),
                                  ("jpeg_decode", t2, t3), ("find_gates", t3, t4),
                                  ("select", t4, t5)):
                    timing[key].append(b - a)
                jpeg_bytes.append(len(data))
                gts.append(gt)
                scored.append([True, not repeat])
        renderer.close()
        print(f"{name}: flight {flight['t'][-1]:.1f} s, {per_segment * args.segments} frames")
    gt = np.array(gts)
    mask = np.array(scored)
    results = {m: summarize(score(np.array(feats[m]), gt, camera, args.tolerance, mask))
               for m in modes}
    frames_empty = ~(gt[..., 2] > 0.5).any(axis=(1, 2))
    for m in modes:
        reported = (np.array(feats[m])[..., 2] > 0.5).any(axis=(1, 2))
        results[m]["frames_without_truth"] = int(frames_empty.sum())
        results[m]["frames_without_truth_with_a_detection"] = int((frames_empty & reported).sum())
    from icarus.bench import provenance

    out = {
        **provenance("python benchmarks/detector.py " + " ".join(
            f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "out")),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "gl": os.environ.get("MUJOCO_GL"), "note": "no GPU: MuJoCo EGL on llvmpipe"},
        "frames": len(gts), "tracks": list(TRACKS), "flights": flights,
        "jpeg_quality": args.quality, "jpeg_kib_mean": float(np.mean(jpeg_bytes) / 1024),
        "tolerance_px": args.tolerance, "offset_deg": args.offset_deg,
        "jitter_deg": args.jitter_deg,
        "ms_per_frame": {k: float(1e3 * np.mean(v)) for k, v in timing.items()},
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    for m in modes:
        r = results[m]
        print(f"{m}: detection {100 * r['detection_rate']:.1f} % (fully in view "
              f"{100 * r['detection_rate_gates_fully_in_view']:.1f} %), wrong "
              f"{r['wrong_corners']}, false positives {r['false_positive_corners']}, error "
              f"mean {r['error_px_mean']:.2f} median {r['error_px_median']:.2f} p95 "
              f"{r['error_px_p95']:.2f} px")
    print("ms per frame:", {k: round(v, 2) for k, v in out["ms_per_frame"].items()})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
