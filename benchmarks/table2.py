"""Reproduce the structure of the paper's Table 2 on the simulated `dengfeng` block.

    python benchmarks/table2.py [--seed 1] [--model rcd] [--error-model motion-compensation]
                                [--priors scenes|fixed] [--out table2.md]

Rows: GCP layouts 0/1/4/5/9/15 x {east strips only, both directions} x {state vector only,
+ self-calibration}, plus the unadjusted stereo positioning (POS orientation, points intersected
from all their rays). Columns: check-point RMS in plane and height (m) against the simulated
truth, with sigma0 and the solve time. Check points are all known points that are not control.
Priors: by default those ``sargeo adjust`` takes with no sigma flags, from the scenes' stated
POS accuracy (``--priors fixed``: the flags 5 m, 0.05 m/s, 0.1 deg, 0.01 deg/s per scene).
"""

import argparse
import time

import numpy as np

from sargeo import adjustment, simulate
from sargeo.simulate import check_rms
from sargeo.resection import Priors

PRIORS = Priors(pos_sigma_m=5.0, pos_drift_sigma_mps=0.05, att_sigma_deg=0.1,
                att_drift_sigma_degps=0.01, cal_sigma_px=20.0)


def subset(block, east_only):
    keep_scene = np.array([(not east_only) or s.strip.startswith("E") for s in block.scenes])
    m = keep_scene[block.meas_scene]
    new_index = np.cumsum(keep_scene) - 1
    scenes = tuple(s for s, k in zip(block.scenes, keep_scene) if k)
    return scenes, m, new_index


def problem(block, layout, east_only):
    scenes, m, new_index = subset(block, east_only)
    n_p = len(block.point_ids)
    known = np.full((n_p, 3), np.nan)
    known[block.known] = block.known_ecef
    ctrl = np.isin(block.point_ids, block.gcp_layouts[layout])
    return adjustment.BlockProblem(scenes, block.point_ids, known,
                                   np.tile(block.preset.gcp_sigma_m, (n_p, 1)), ctrl,
                                   block.meas_point[m], new_index[block.meas_scene[m]],
                                   block.meas_line[m], block.meas_column[m],
                                   np.full(m.sum(), block.preset.sigma_px))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--model", default="rcd", choices=["rcd", "rd"])
    ap.add_argument("--layouts", default="0,1,4,5,9,15")
    ap.add_argument("--error-model", default="motion-compensation",
                    choices=["motion-compensation", "basic"])
    ap.add_argument("--priors", default="scenes", choices=["scenes", "fixed"])
    ap.add_argument("--out", help="also write the table (Markdown) to this file")
    ap.add_argument("--noise-px", type=float, default=None,
                    help="measurement noise (px; default the preset's 0.5)")
    ap.add_argument("--error-scale", type=float, default=1.0,
                    help="multiply the POS, calibration and GCP errors of the preset")
    a = ap.parse_args()
    t0 = time.perf_counter()
    base = simulate.preset("dengfeng")
    k = a.error_scale
    over = dict(pos_offset_sigma_m=k * base.pos_offset_sigma_m,
                pos_drift_sigma_mps=k * base.pos_drift_sigma_mps,
                scene_offset_sigma_m=k * base.scene_offset_sigma_m,
                velocity_bias_sigma_mps=k * base.velocity_bias_sigma_mps,
                wobble_m=k * base.wobble_m,
                turbulence_m=tuple(k * v for v in base.turbulence_m),
                doppler_error_hz=k * base.doppler_error_hz,
                scene_doppler_error_hz=k * base.scene_doppler_error_hz,
                gcp_sigma_m=tuple(k * v for v in base.gcp_sigma_m),
                error_model=a.error_model)
    if a.noise_px is not None:
        over["sigma_px"] = a.noise_px
    block = simulate.simulate_block(simulate.preset("dengfeng", **over), a.seed)
    priors = PRIORS if a.priors == "fixed" else Priors.from_scenes(block.scenes)
    print(f"priors: {priors}")
    print(f"simulated dengfeng ({a.error_model}) seed {a.seed}: {len(block.scenes)} scenes, "
          f"{len(block.point_ids)} points, {block.meas_point.size} measurements "
          f"({time.perf_counter() - t0:.1f} s)")
    rows = []
    for east_only in (True, False):
        name = "east only" if east_only else "both directions"
        prob = problem(block, "0", east_only)
        pts = adjustment.pos_intersection(prob, adjustment.AdjustmentOptions(model=a.model))
        mask = block.known & np.isfinite(pts[:, 0])
        rows.append((name, "unadjusted (POS)", "-", *check_rms(block, pts, mask), np.nan, np.nan,
                     int(mask.sum())))
        for selfcal in (False, True):
            for layout in a.layouts.split(","):
                prob = problem(block, layout, east_only)
                opts = adjustment.AdjustmentOptions(model=a.model, self_calibration=selfcal,
                                                    priors=priors, point_precision=False)
                t1 = time.perf_counter()
                res = adjustment.adjust(prob, opts)
                dt = time.perf_counter() - t1
                chk = block.known & ~prob.control & res.used_points
                rows.append((name, "+ self-calibration" if selfcal else "state vector", layout,
                             *check_rms(block, res.points_ecef, chk), res.sigma0, dt,
                             int(chk.sum())))
                print(f"{rows[-1][0]:16} {rows[-1][1]:19} GCP {layout:>2}: plane "
                      f"{rows[-1][3]:.3f} m height {rows[-1][4]:.3f} m sigma0 "
                      f"{res.sigma0:.3f} ({dt:.1f} s{'' if res.converged else ', NOT CONVERGED'})",
                      flush=True)
    head = ("| strips | orientation | GCPs | check RMS plane (m) | check RMS height (m) | "
            "sigma0 | check points | time (s) |\n|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        s0 = "-" if np.isnan(r[5]) else f"{r[5]:.3f}"
        tt = "-" if np.isnan(r[6]) else f"{r[6]:.1f}"
        lines.append(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.3f} | {r[4]:.3f} | {s0} | {r[7]} | {tt} |")
    table = "\n".join(lines)
    print(table)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write(table + "\n")


if __name__ == "__main__":
    main()
