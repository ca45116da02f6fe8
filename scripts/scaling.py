#!/usr/bin/env python3
"""Tracking cost against cameras x markers (docs/speed.md): simulates a ring studio with 2, 4,
8 and 16 cameras at 100 fps and the 15-, 39- and 53-marker sets, tracks each with one worker
thread, and writes the CPU time per frame (user + system, whole `trellis track` process: load,
start-up, tracking, relabelling, output) to OUT/scaling.csv and a figure to OUT/scaling.svg.

CPU time of one thread, not wall-clock, so the figure does not depend on what else the machine
runs. Usage: scripts/scaling.py [--trellis target/release/trellis] [--seconds 2] [--out docs/speed]
"""
import argparse, csv, os, resource, subprocess, sys, tempfile, json

SETS = [("paper15", 15), ("fullbody", 39), ("production53", 53)]
CAMERAS = [2, 4, 8, 16]
SCENE = """seed = 1
fps = 100.0
duration = {seconds}
[subject]
markers = "{set}"
[motion]
kind = "dance"
[rig]
kind = "ring"
count = {cameras}
radius = 4.5
height = 2.5
target = [0.0, 0.0, 1.0]
image = [640, 480]
hfov_deg = 60.0
[sensor]
noise_px = 1.0
detect_prob = 0.95
false_alarms = 1.0
merge_radius_px = 2.0
"""


def cpu_of(cmd, env):
    """CPU seconds (user + system) of a child process run to completion."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def svg(rows, path):
    """A scatter of ms/frame against cameras x markers, one colour per marker set, with the
    least-squares line a + b (cameras x markers)."""
    W, H, L, B, R, T = 640, 420, 70, 55, 20, 30
    xmax = max(r["pairs"] for r in rows) * 1.05
    ymax = max(r["ms_per_frame"] for r in rows) * 1.1
    n = len(rows)
    mx = sum(r["pairs"] for r in rows) / n
    my = sum(r["ms_per_frame"] for r in rows) / n
    k = sum((r["pairs"] - mx) * (r["ms_per_frame"] - my) for r in rows) / sum((r["pairs"] - mx) ** 2 for r in rows)
    a0 = my - k * mx
    X = lambda x: L + (W - L - R) * x / xmax
    Y = lambda y: H - B - (H - B - T) * y / ymax
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
           f'<rect width="{W}" height="{H}" fill="white"/>',
           f'<line x1="{L}" y1="{H-B}" x2="{W-R}" y2="{H-B}" stroke="black"/>',
           f'<line x1="{L}" y1="{H-B}" x2="{L}" y2="{T}" stroke="black"/>']
    for i in range(6):
        x, y = xmax * i / 5, ymax * i / 5
        out.append(f'<text x="{X(x):.0f}" y="{H-B+16}" text-anchor="middle">{x:.0f}</text>')
        out.append(f'<text x="{L-6}" y="{Y(y)+4:.0f}" text-anchor="end">{y:.1f}</text>')
    out.append(f'<text x="{(L+W-R)/2:.0f}" y="{H-12}" text-anchor="middle">cameras × markers</text>')
    out.append(f'<text x="16" y="{(T+H-B)/2:.0f}" text-anchor="middle" transform="rotate(-90 16 {(T+H-B)/2:.0f})">CPU ms per frame (one thread)</text>')
    out.append(f'<line x1="{X(0):.1f}" y1="{Y(a0):.1f}" x2="{X(xmax):.1f}" y2="{Y(a0+k*xmax):.1f}" stroke="gray" stroke-dasharray="5,4"/>')
    colours = {"paper15": "#1f77b4", "fullbody": "#d62728", "production53": "#2ca02c"}
    for r in rows:
        c = colours[r["set"]]
        out.append(f'<circle cx="{X(r["pairs"]):.1f}" cy="{Y(r["ms_per_frame"]):.1f}" r="4" fill="{c}"/>')
        out.append(f'<text x="{X(r["pairs"])+6:.1f}" y="{Y(r["ms_per_frame"])-6:.1f}" font-size="10">{r["cameras"]}</text>')
    for i, (name, m) in enumerate(SETS):
        out.append(f'<circle cx="{L+20}" cy="{T+10+16*i}" r="4" fill="{colours[name]}"/>')
        out.append(f'<text x="{L+30}" y="{T+14+16*i}">{name} ({m} markers)</text>')
    out.append(f'<text x="{L+20}" y="{T+14+16*3}" fill="gray">least squares: {a0:.2f} ms + {1e3*k:.1f} µs per camera-marker</text>')
    out.append("</svg>")
    open(path, "w").write("\n".join(out) + "\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trellis", default="target/release/trellis")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--out", default="docs/speed")
    ap.add_argument("--plot-only", action="store_true", help="redraw OUT/scaling.svg from OUT/scaling.csv")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    if a.plot_only:
        rows = [{k: (v if k == "set" else float(v)) for k, v in r.items()}
                for r in csv.DictReader(open(os.path.join(a.out, "scaling.csv")))]
        return svg(rows, os.path.join(a.out, "scaling.svg"))
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, m in SETS:
            for c in CAMERAS:
                scene = os.path.join(tmp, f"{name}-{c}.toml")
                open(scene, "w").write(SCENE.format(seconds=a.seconds, set=name, cameras=c))
                seq, res = os.path.join(tmp, f"seq-{name}-{c}"), os.path.join(tmp, f"res-{name}-{c}")
                subprocess.run([a.trellis, "simulate", "--scene", scene, "--out", seq], check=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                cpu = cpu_of([a.trellis, "track", seq, "--out", res], env)
                summary = json.load(open(os.path.join(res, "summary.json")))
                frames = summary["frames"]
                row = {"set": name, "markers": m, "cameras": c, "pairs": c * m, "frames": frames,
                       "ms_per_frame": 1e3 * cpu / frames, "wall_ms_per_frame": summary["ms_per_frame"]}
                rows.append(row)
                print(f'{name:13s} {c:2d} cameras: {row["ms_per_frame"]:7.2f} CPU ms/frame '
                      f'({1e3*row["ms_per_frame"]/row["pairs"]:.2f} µs per camera-marker)', flush=True)
    with open(os.path.join(a.out, "scaling.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    svg(rows, os.path.join(a.out, "scaling.svg"))


if __name__ == "__main__":
    sys.exit(main())
