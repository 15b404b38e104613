"""The whole pipeline on the whole paper block: simulate -> match -> adjust -> ortho + mosaic.

    python benchmarks/bench_block.py [--dir DIR] [--pixel-scale 4] [--spacing 400]
                                     [--workers 2] [--skip-single]
    python benchmarks/bench_block.py --preset small --pixel-scale 2 --ortho-only \
                                     [--baseline CHECKOUT] [--repeat 2]

1. `sargeo simulate dengfeng --images --pixel-scale K` (99 scenes, 1.24 m x 1.0 m pixels at
   K = 4: 0.73 G pixels; cached in DIR);
2. `sargeo match` of all 99 scenes (tie points every --spacing metres, the known points
   transferred from their reference measurement);
3. `sargeo adjust` with the 5-GCP layout, self-calibration;
4. `sargeo ortho --out-dir --mosaic --layers source` with the adjusted orientation on a
   --workers LocalCluster, again in one process (--workers 0) unless --skip-single, and with
   the POS orientation (no mosaic);
5. seams: phase correlation of every pair of overlapping per-scene orthos (log amplitude,
   256 x 256 px windows wholly inside both), in output pixels, adjusted vs POS;
6. the time of 1,000 scenes of 117 M pixels on N workers, from the measured cost per output
   pixel.

A smaller block: ``--preset small`` (12 scenes; ``--pixel-scale 2``: 84 M image pixels).
``--ortho-only`` skips matching and adjustment and times step 4 alone, with the POS
orientation, ``--repeat`` times (the best of them per stage is reported, with the load
average: the machine may be shared); ``--baseline CHECKOUT`` runs the same ortho with the
sargeo of another checkout (e.g. the commit before a change) in turn with this one, in the
same run, and compares the outputs (full resolution bit for bit, overviews).

Every stage prints its wall time and throughput.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def sargeo(*argv, log=None, checkout=None):
    """Run a sargeo command (of the sargeo in ``checkout`` if given) and time it."""
    env = None
    if checkout is None:
        cmd = [sys.executable, "-m", "sargeo_cli.main", *[str(a) for a in argv]]
    else:
        # the checkout's cli as sargeo_cli, the name its commands are imported by (which an
        # installed sargeo's finder would otherwise resolve to the installed cli)
        boot = (f"import sys; sys.path.insert(0, {str(checkout)!r}); import cli; "
                "sys.modules['sargeo_cli'] = cli; from sargeo_cli.main import main; "
                "sys.exit(main(sys.argv[1:]))")
        cmd = [sys.executable, "-c", boot, *[str(a) for a in argv]]
        env = dict(os.environ, PYTHONPATH=str(checkout))   # the dask workers too
    t0 = time.perf_counter()
    with open(log, "a") if log else open(os.devnull, "w") as fh:
        r = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
    dt = time.perf_counter() - t0
    if r.returncode not in (0,):
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}); see {log}")
    return dt


def stage_seconds(log):
    """The 'stage seconds' line the ortho command logs last."""
    for line in reversed(Path(log).read_text().splitlines()):
        if "stage seconds:" in line:
            return dict((k, float(v)) for k, v in (p.split() for p in
                                                   line.split("stage seconds:")[1].split(",")))
    return {}


def windows_of(folder):
    """Per-scene ortho: (data, row offset, col offset) on the common grid."""
    import rasterio
    out = {}
    ref = None
    for p in sorted(Path(folder).glob("*.tif")):
        with rasterio.open(p) as ds:
            t = ds.transform
            if ref is None:
                ref = (t.c, t.f, t.a)
            out[p.stem] = (ds.read(1, out_dtype=np.float32),
                           int(round((t.f - ref[1]) / t.e)), int(round((t.c - ref[0]) / t.a)))
    return out


def seam_shifts(folder, win=256, min_response=0.05):
    """|shift| (output px) of every overlapping pair, by phase correlation of log amplitude
    in a window wholly inside both orthos."""
    import cv2
    w = windows_of(folder)
    ids = sorted(w)
    shifts = {}
    for i, a in enumerate(ids):
        da, ra, ca = w[a]
        for b in ids[i + 1:]:
            db, rb, cb = w[b]
            r0, c0 = max(ra, rb), max(ca, cb)
            r1 = min(ra + da.shape[0], rb + db.shape[0])
            c1 = min(ca + da.shape[1], cb + db.shape[1])
            if r1 - r0 < win or c1 - c0 < win:
                continue
            pa = da[r0 - ra:r1 - ra, c0 - ca:c1 - ca]
            pb = db[r0 - rb:r1 - rb, c0 - cb:c1 - cb]
            both = (np.isfinite(pa) & np.isfinite(pb) & (pa > 0) & (pb > 0)).astype(np.uint8)
            # the window centre farthest inside the common area
            dist = cv2.distanceTransform(both, cv2.DIST_L1, 3)
            if dist.max() < win / 2:
                continue
            y, x = np.unravel_index(np.argmax(dist), dist.shape)
            sl = (slice(y - win // 2, y + win // 2), slice(x - win // 2, x + win // 2))
            la = cv2.blur(np.log(pa[sl]).astype(np.float64), (3, 3))
            lb = cv2.blur(np.log(pb[sl]).astype(np.float64), (3, 3))
            hann = cv2.createHanningWindow((win, win), cv2.CV_64F)
            (dx, dy), resp = cv2.phaseCorrelate(la - la.mean(), lb - lb.mean(), hann)
            if resp >= min_response:
                shifts[(a, b)] = float(np.hypot(dx, dy))
    return shifts


def compare_outputs(a, b):
    """Per output of folder ``a`` against the same name in ``b``: full resolution identical
    (the profile but for the interleave, tags, band descriptions, values with NaN as NaN),
    the largest relative difference of the overviews per band, the rio-cogeo validity of
    ``b``'s, and the interleave of each if they differ."""
    import rasterio
    from rio_cogeo.cogeo import cog_validate
    rows = []
    for p in sorted(Path(a).glob("*.tif")):
        q = Path(b) / p.name
        with rasterio.open(p) as o, rasterio.open(q) as n:
            same = all(str(o.profile[k]) == str(n.profile.get(k)) for k in o.profile
                       if k != "interleave") and \
                o.tags() == n.tags() and o.descriptions == n.descriptions
            il = (o.profile.get("interleave"), n.profile.get("interleave"))
            full = same and np.array_equal(o.read(), n.read(), equal_nan=True)
            ovr = []
            for lv in range(len(o.overviews(1))):
                with rasterio.open(p, overview_level=lv) as oo, \
                        rasterio.open(q, overview_level=lv) as nn:
                    x, y = oo.read(), nn.read()
                per_band = []
                for k in range(x.shape[0]):
                    f = np.isfinite(x[k]) & np.isfinite(y[k])
                    nan_same = np.array_equal(np.isnan(x[k]), np.isnan(y[k]))
                    rel = (np.abs(y[k][f].astype(float) - x[k][f]) /
                           np.maximum(np.abs(x[k][f]), 1e-30)).max() if f.any() else 0.0
                    per_band.append((nan_same, float(rel)))
                ovr.append(per_band)
        rows.append((p.name, full, ovr, cog_validate(str(q), quiet=True)[0],
                     "" if il[0] == il[1] else f"; interleave {il[0]} -> {il[1]}"))
    return rows


def ortho_only(a, d, blk, log):
    """Step 4 alone (POS orientation, mosaic with the source layer), ``--repeat`` times,
    in turn with the ``--baseline`` checkout's sargeo."""
    import rasterio
    versions = [("this", None)] + ([("baseline", a.baseline)] if a.baseline else [])
    best = {}
    for rep in range(a.repeat):
        for name, checkout in versions:
            od = d / f"ortho-only-{a.preset}-x{a.pixel_scale}-{name}-w{a.workers}"
            argv = ["ortho", blk / "scenes", "--dem", blk / "dem.tif", "--out-dir", od,
                    "--workers", a.workers, "--mosaic", od / "mosaic.tif", "--layers", "source"]
            open(log, "a").write(f"--- ortho-only {name} run {rep + 1}\n")
            load = os.getloadavg()[0]
            dt = sargeo(*argv, log=log, checkout=checkout)
            st = stage_seconds(log)
            cogs = st.get("scene_cogs", 0.0) + st.get("mosaic", 0.0)
            print(f"ortho ({name}, run {rep + 1}, load {load:.1f}): {dt:.1f} s in all; tiles "
                  f"{st.get('tiles', 0):.1f} s, scene COGs {st.get('scene_cogs', 0):.1f} s, "
                  f"mosaic {st.get('mosaic', 0):.1f} s: COGs + mosaic "
                  f"{100 * cogs / max(st.get('tiles', 1e-9), 1e-9):.0f} % of the tiles")
            b = best.setdefault(name, {})
            for k, v in list(st.items()) + [("command", dt)]:
                b[k] = min(b.get(k, np.inf), v)
    opx = 0
    for p in (d / f"ortho-only-{a.preset}-x{a.pixel_scale}-this-w{a.workers}").glob("*.tif"):
        if p.name != "mosaic.tif":
            with rasterio.open(p) as ds:
                opx += ds.width * ds.height
    for name, b in best.items():
        cogs = b.get("scene_cogs", 0.0) + b.get("mosaic", 0.0)
        print(f"best of {a.repeat} ({name}): command {b['command']:.1f} s, tiles "
              f"{b.get('tiles', 0):.1f} s ({opx / b.get('tiles', 1e-9) / 1e6:.1f} M px/s over "
              f"{opx / 1e6:.0f} M px of scene windows), scene COGs {b.get('scene_cogs', 0):.1f} "
              f"s, mosaic {b.get('mosaic', 0):.1f} s: {100 * cogs / b.get('tiles', 1e-9):.0f} %")
    if a.baseline:
        tag = f"{a.preset}-x{a.pixel_scale}"
        for nm, full, ovr, valid, il in compare_outputs(d / f"ortho-only-{tag}-baseline-w{a.workers}",
                                                    d / f"ortho-only-{tag}-this-w{a.workers}"):
            worst = [max(r for _, r in lv) for lv in zip(*ovr)] if ovr else []
            nan_same = all(ns for lv in ovr for ns, _ in lv)
            print(f"  {nm}: full resolution identical {full}, COG valid {valid}; overviews, "
                  f"largest relative difference per band {['%.2g' % w for w in worst]}"
                  f" (nodata the same: {nan_same}){il}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default="/tmp/sargeo-bench-block")
    ap.add_argument("--pixel-scale", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--spacing", type=float, default=400.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-single", action="store_true")
    ap.add_argument("--preset", default="dengfeng", choices=("dengfeng", "small"))
    ap.add_argument("--ortho-only", action="store_true",
                    help="time the ortho (POS orientation) alone, --repeat times")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--baseline", help="a sargeo checkout to run the same ortho with")
    a = ap.parse_args()
    d = Path(a.dir)
    blk = d / f"{a.preset}-x{a.pixel_scale}-s{a.seed}"
    log = d / "bench_block.log"
    d.mkdir(parents=True, exist_ok=True)
    print(f"work folder {d} (log {log})")
    if not (blk / "images").exists():
        dt = sargeo("simulate", a.preset, "--images", "--pixel-scale", a.pixel_scale,
                    "--seed", a.seed, "--out", blk, "--overwrite", log=log)
        print(f"simulate: {dt:.0f} s")
    import rasterio
    scenes = sorted((blk / "scenes").glob("*.json"))
    px = 0
    for p in (blk / "images").glob("*.tif"):
        with rasterio.open(p) as ds:
            px += ds.width * ds.height
    print(f"block: {len(scenes)} scenes, {px / 1e9:.2f} G image pixels")
    if a.ortho_only:
        return ortho_only(a, d, blk, log)
    ties = d / "ties.csv"
    if not ties.exists():
        dt = sargeo("match", blk / "scenes", "--dem", blk / "dem.tif", "--out", ties,
                    "--spacing", a.spacing, "--points", blk / "points.csv",
                    "--reference-measurements", blk / "measurements.csv", "--report",
                    d / "match.json", log=log)
        rep = json.loads((d / "match.json").read_text())
        print(f"match: {dt:.0f} s (command; matching {rep['seconds']:.0f} s), "
              f"{rep['candidates']} candidates, {rep['points_measured']} points with "
              f"{rep['measurements']} measurements, {rep['pairs_per_second']:.1f} pair "
              f"measurements/s, tie points per overlap min "
              f"{rep['tie_points_per_overlap']['min']}, median "
              f"{rep['tie_points_per_overlap']['median']:g}")
    n_meas = sum(1 for _ in open(ties)) - 1
    layouts = json.loads((blk / "gcp_layouts.json").read_text())
    ori = d / "adjusted.json"
    dt = sargeo("adjust", blk / "scenes", "--measurements", ties, "--points",
                blk / "points.csv", "--control", ",".join(layouts["5"]), "--self-calibration",
                "--out", ori, "--report", d / "adjust.json", "--points-out",
                d / "adjusted.csv", log=log)
    rep = json.loads((d / "adjust.json").read_text())
    chk = rep.get("check", {})
    print(f"adjust: {dt:.1f} s (command), {n_meas} measurements, sigma0 "
          f"{rep.get('sigma0', float('nan')):.3f}, check RMS plane/height "
          f"{chk.get('rms_plane_m', float('nan')):.3f}/{chk.get('rms_height_m', float('nan')):.3f}"
          f" m at {chk.get('count', 0)} check points")
    runs = [("adjusted", a.workers, True, ori)]
    if not a.skip_single:
        runs.append(("adjusted", 0, True, ori))
    runs.append(("pos", a.workers, False, None))
    out_px = {}
    for name, workers, mosaic, orientation in runs:
        od = d / f"ortho-{name}-w{workers}"
        argv = ["ortho", blk / "scenes", "--dem", blk / "dem.tif", "--out-dir", od,
                "--workers", workers]
        if orientation is not None:
            argv += ["--orientation", orientation]
        if mosaic:
            argv += ["--mosaic", od / "mosaic.tif", "--layers", "source"]
        open(log, "a").write(f"--- ortho {name} workers {workers}\n")
        dt = sargeo(*argv, log=log)
        st = stage_seconds(log)
        opx = 0
        for p in od.glob("*.tif"):
            if p.name != "mosaic.tif":
                with rasterio.open(p) as ds:
                    opx += ds.width * ds.height
        out_px[(name, workers)] = (opx, st)
        mos = ""
        if mosaic:
            with rasterio.open(od / "mosaic.tif") as ds:
                mos = (f", mosaic {ds.width} x {ds.height} in {st.get('mosaic', 0):.0f} s "
                       f"({ds.width * ds.height / max(st.get('mosaic', 1e-9), 1e-9) / 1e6:.1f}"
                       " M px/s)")
        print(f"ortho ({name}, {'workers ' + str(workers) if workers else 'one process'}): "
              f"{dt:.0f} s in all; tiles {st.get('tiles', 0):.0f} s = "
              f"{opx / max(st.get('tiles', 1e-9), 1e-9) / 1e6:.2f} M output px/s over "
              f"{opx / 1e6:.0f} M px of scene windows; scene COGs {st.get('scene_cogs', 0):.0f}"
              f" s{mos}")
    if not a.skip_single:
        w2 = out_px[("adjusted", a.workers)][1].get("tiles", np.nan)
        w0 = out_px[("adjusted", 0)][1].get("tiles", np.nan)
        print(f"LocalCluster of {a.workers} vs one process, tile stage: {w2:.1f} s vs "
              f"{w0:.1f} s ({(w2 / w0 - 1) * 100:+.1f} %)")
    for name in ("adjusted", "pos"):
        s = seam_shifts(d / f"ortho-{name}-w{a.workers}")
        v = np.array(list(s.values()))
        print(f"seams ({name} orientation): {v.size} overlapping pairs, |shift| median "
              f"{np.median(v):.3f} px, 90th percentile {np.percentile(v, 90):.3f} px, max "
              f"{v.max():.3f} px")
    opx, st = out_px[("adjusted", a.workers)]
    per_px = st.get("tiles", np.nan) * a.workers / opx        # worker-seconds per output px
    ratio = opx / px                                           # output px per image px
    total = 1000 * 117e6 * ratio * per_px
    print(f"cost {per_px * 1e9:.0f} worker-ns per output pixel ({ratio:.2f} output px per "
          f"image px at this resolution); 1,000 scenes of 117 M px: {total / 3600:.1f} "
          f"worker-hours, {total / 3600 / 16:.1f} h on 16 workers, {total / 3600 / 64:.2f} h "
          f"on 64 (tiles only)")


if __name__ == "__main__":
    main()
