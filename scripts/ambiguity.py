#!/usr/bin/env python3
"""How often a frame holds two markers' detections that one camera cannot tell apart: for each
sequence folder (written by `trellis simulate`, with its truth/), the share of frames in which
some camera has two detections of different markers closer than 1, 2, 3 px, and a ceiling on
frame accuracy: the mean over frames of the product, over the frame's pairs of marker
detections in one camera, of Phi(d / (sqrt(2) sigma)) — the chance that detection noise sigma
does not swap two detections d apart, with d the observed distance standing in for the true
one, and again with d raised to the merge radius (no two unmerged markers are closer than it
before noise): two rough ceilings, the truth between them (docs/speed.md).
Also a ceiling on detection accuracy: each such pair swaps (two wrong labels) with chance
1 - Phi(d / (sqrt(2) sigma)), and a false alarm d from a marker's detection takes its label
(two wrong) with chance 1 - Phi(d / (2 sigma)) — even knowing the marker's true projection.
Without --sigma / --merge, each sequence's own (truth/variation.toml's [sensor]) are used.
Usage: scripts/ambiguity.py [--sigma 1.0] [--merge 2.0] SEQDIR...
"""
import argparse, collections, csv, math

def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma", type=float, help="detection noise sigma (px) [default: the sequence's]")
    ap.add_argument("--merge", type=float, help="the sensor's merge radius (px) [default: the sequence's, else 0]")
    ap.add_argument("seqdirs", nargs="+")
    a = ap.parse_args()
    print("| sequence | σ (px) | frames | pair < 1 px | < 2 px | < 3 px | frame ceiling (observed d) | (d ≥ merge radius) "
          "| detection ceiling (observed d) | (d ≥ merge radius) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for seq in a.seqdirs:
        drawn = sensor_of(seq)
        sigma = a.sigma if a.sigma is not None else drawn.get("noise_px", 1.0)
        merge = a.merge if a.merge is not None else drawn.get("merge_radius_px", 0.0)
        det, n = {}, collections.Counter()
        with open(f"{seq}/observations/detections.csv") as f:
            for r in csv.DictReader(f):
                k = (int(r["frame"]), int(r["camera"]))
                det[k + (n[k],)] = (float(r["x"]), float(r["y"]))
                n[k] += 1
        marked, alarms = collections.defaultdict(list), collections.defaultdict(list)
        with open(f"{seq}/truth/labels.csv") as f:
            for r in csv.DictReader(f):
                k = (int(r["frame"]), int(r["camera"]), int(r["detection"]))
                (alarms if r["label"] == "FA" else marked)[k[:2]].append(det[k])
        frames = 1 + max(k[0] for k in n)
        closest = [math.inf] * frames
        ok = [1.0] * frames
        ok_merged = [1.0] * frames
        no_swap = lambda d: 0.5 * (1 + math.erf(d / (2 * sigma)))
        # A false alarm against one noisy detection: half the spread of two noisy ones.
        no_take = lambda d: 0.5 * (1 + math.erf(d / (2 * math.sqrt(2) * sigma)))
        wrong, wrong_merged = 0.0, 0.0
        for (f, c), pts in marked.items():
            for i, p in enumerate(pts):
                for q in pts[i + 1:]:
                    d = math.dist(p, q)
                    closest[f] = min(closest[f], d)
                    if d < 6 * sigma:
                        ok[f] *= no_swap(d)
                        ok_merged[f] *= no_swap(max(d, merge))
                        wrong += 2 * (1 - no_swap(d))
                        wrong_merged += 2 * (1 - no_swap(max(d, merge)))
                for q in alarms.get((f, c), []):
                    d = math.dist(p, q)
                    if d < 8 * sigma:
                        wrong += 2 * (1 - no_take(d))
                        wrong_merged += 2 * (1 - no_take(max(d, merge)))
        total = sum(n.values())
        share = [sum(c < d for c in closest) / frames for d in (1, 2, 3)]
        print(f"| {seq} | {sigma:.2f} | {frames} | " + " | ".join(f"{s:.3f}" for s in share)
              + f" | {sum(ok) / frames:.3f} | {sum(ok_merged) / frames:.3f}"
              + f" | {1 - wrong / total:.4f} | {1 - wrong_merged / total:.4f} |")


def sensor_of(seq):
    """The [sensor] values of the sequence's truth/variation.toml ({} when it has none)."""
    try:
        import tomllib
        with open(f"{seq}/truth/variation.toml", "rb") as f:
            return tomllib.load(f).get("sensor", {})
    except (OSError, ValueError):
        return {}

if __name__ == "__main__":
    main()
