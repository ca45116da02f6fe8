#!/usr/bin/env python3
"""How often a frame holds two markers' detections that one camera cannot tell apart: for each
sequence folder (written by `trellis simulate`, with its truth/), the share of frames in which
some camera has two detections of different markers closer than 1, 2, 3 px, and a ceiling on
frame accuracy: the mean over frames of the product, over the frame's pairs of marker
detections in one camera, of Phi(d / (sqrt(2) sigma)) — the chance that detection noise sigma
does not swap two detections d apart, with d the observed distance standing in for the true
one, and again with d raised to the merge radius (no two unmerged markers are closer than it
before noise): two rough ceilings, the truth between them (docs/speed.md).
Usage: scripts/ambiguity.py --sigma 1.0 --merge 2.0 SEQDIR...
"""
import argparse, collections, csv, math

def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma", type=float, default=1.0, help="detection noise sigma (px)")
    ap.add_argument("--merge", type=float, default=0.0, help="the sensor's merge radius (px)")
    ap.add_argument("seqdirs", nargs="+")
    a = ap.parse_args()
    print("| sequence | frames | pair < 1 px | < 2 px | < 3 px | ceiling (observed d) | ceiling (d ≥ merge radius) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for seq in a.seqdirs:
        det, n = {}, collections.Counter()
        with open(f"{seq}/observations/detections.csv") as f:
            for r in csv.DictReader(f):
                k = (int(r["frame"]), int(r["camera"]))
                det[k + (n[k],)] = (float(r["x"]), float(r["y"]))
                n[k] += 1
        marked = collections.defaultdict(list)
        with open(f"{seq}/truth/labels.csv") as f:
            for r in csv.DictReader(f):
                if r["label"] != "FA":
                    k = (int(r["frame"]), int(r["camera"]), int(r["detection"]))
                    marked[k[:2]].append(det[k])
        frames = 1 + max(k[0] for k in n)
        closest = [math.inf] * frames
        ok = [1.0] * frames
        ok_merged = [1.0] * frames
        no_swap = lambda d: 0.5 * (1 + math.erf(d / (2 * a.sigma)))
        for (f, _), pts in marked.items():
            for i, p in enumerate(pts):
                for q in pts[i + 1:]:
                    d = math.dist(p, q)
                    closest[f] = min(closest[f], d)
                    if d < 6 * a.sigma:
                        ok[f] *= no_swap(d)
                        ok_merged[f] *= no_swap(max(d, a.merge))
        share = [sum(c < d for c in closest) / frames for d in (1, 2, 3)]
        print(f"| {seq} | {frames} | " + " | ".join(f"{s:.3f}" for s in share) + f" | {sum(ok) / frames:.3f} | {sum(ok_merged) / frames:.3f} |")

if __name__ == "__main__":
    main()
