"""The adjustment under the errors real blocks have: the figures the README and issue 13 quote.

    python benchmarks/block_errors.py free-net [--seeds 1-10]
    python benchmarks/block_errors.py robust [--seeds 7]

free-net: the simulated `dengfeng` block (motion-compensation error model), both directions,
no GCP, the priors `sargeo adjust` takes by default (the scenes' pos_accuracy): check RMS in
plane and height of the unadjusted POS stereo and of the free net (state vector, and with
self-calibration), with the free net's predicted height precision; then the RMS over seeds.

robust: the 12-scene `small` block (both error models), its 9.2 px range delay adjusted
without self-calibration under a tight 0.2 m POS prior (a model that misses a systematic
error): check RMS of plain least squares and of the robust default, the rejections and the
model-error message; then the same block with 3 % blunders: blunders caught, false rejections.
"""

import argparse

import numpy as np

from sargeo import adjustment, simulate
from sargeo.geodesy import enu_basis, geodetic
from sargeo.resection import Priors
from sargeo.simulate import check_rms

TIGHT = Priors(pos_sigma_m=0.2, pos_drift_sigma_mps=0.05, att_sigma_deg=0.1,
               att_drift_sigma_degps=0.01, cal_sigma_px=20.0)


def seeds(text):
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(v) for v in text.split(",")]


def problem(b, layout):
    n_p = len(b.point_ids)
    known = np.full((n_p, 3), np.nan)
    known[b.known] = b.known_ecef
    ctrl = np.isin(b.point_ids, b.gcp_layouts[layout])
    return adjustment.BlockProblem(b.scenes, b.point_ids, known,
                                   np.tile(b.preset.gcp_sigma_m, (n_p, 1)), ctrl,
                                   b.meas_point, b.meas_scene, b.meas_line, b.meas_column,
                                   np.full(b.meas_point.size, b.preset.sigma_px))


def free_net(seed_list):
    print("seed | POS plane / height | state vector | self-calibration | predicted height sd")
    rows = []
    for seed in seed_list:
        b = simulate.simulate_block(simulate.preset("dengfeng"), seed)
        pri = Priors.from_scenes(b.scenes)
        prob = problem(b, "0")
        pts = adjustment.pos_intersection(prob)
        r = list(check_rms(b, pts, b.known & np.isfinite(pts[:, 0])))
        sd = []
        for selfcal in (False, True):
            res = adjustment.adjust(prob, adjustment.AdjustmentOptions(
                self_calibration=selfcal, priors=pri))
            chk = b.known & res.used_points
            r += list(check_rms(b, res.points_ecef, chk))
            sd.append(float(np.sqrt(np.mean(res.point_sd_enu[chk, 2] ** 2))))
        rows.append(r)
        print(f"{seed} | {r[0]:.2f} / {r[1]:.2f} | {r[2]:.2f} / {r[3]:.2f} | "
              f"{r[4]:.2f} / {r[5]:.2f} | {sd[0]:.2f} / {sd[1]:.2f}", flush=True)
    q = np.sqrt(np.mean(np.array(rows) ** 2, axis=0))
    print(f"RMS over seeds {seed_list[0]}-{seed_list[-1]} | {q[0]:.2f} / {q[1]:.2f} | "
          f"{q[2]:.2f} / {q[3]:.2f} | {q[4]:.2f} / {q[5]:.2f}")


def _check(b, res, prob):
    chk = b.known & ~prob.control & res.used_points
    d = res.points_ecef[chk] - b.point_truth_ecef[chk]
    g = geodetic(b.point_truth_ecef[chk])
    e = np.einsum("nij,nj->ni", enu_basis(g[:, 0], g[:, 1]), d)
    return np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)), np.sqrt(np.mean(e[:, 2] ** 2))


def robust(seed_list):
    for model in ("basic", "motion-compensation"):
        for seed in seed_list:
            b = simulate.simulate_block(simulate.preset("small", error_model=model), seed)
            prob = problem(b, "5")
            plain = adjustment.adjust(prob, adjustment.AdjustmentOptions(priors=TIGHT,
                                                                         robust=False))
            rob = adjustment.adjust(prob, adjustment.AdjustmentOptions(priors=TIGHT))
            p0, h0 = _check(b, plain, prob)
            p1, h1 = _check(b, rob, prob)
            print(f"{model}, seed {seed}: plain LS sigma0 {plain.sigma0:.2f}, check plane "
                  f"{p0:.3f} m height {h0:.3f} m | robust: plane {p1:.3f} m height {h1:.3f} m, "
                  f"{int(rob.rejected.sum())} rejected")
            print("   " + rob.statistics.get("model_error", {}).get("message", "no model error"))
            d = simulate.simulate_block(simulate.preset("small", error_model=model,
                                                        blunder_fraction=0.03), seed)
            res = adjustment.adjust(problem(d, "5"), adjustment.AdjustmentOptions(priors=TIGHT))
            bl = d.meas_blunder
            print(f"   with 3 % blunders ({int(bl.sum())}): {100 * res.rejected[bl].mean():.1f} "
                  f"% caught, {100 * res.rejected[~bl].mean():.2f} % false rejections")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=["free-net", "robust"])
    ap.add_argument("--seeds", default=None, help="e.g. 1-10 or 1,2,3")
    a = ap.parse_args()
    if a.part == "free-net":
        free_net(seeds(a.seeds or "1-10"))
    else:
        robust(seeds(a.seeds or "7"))


if __name__ == "__main__":
    main()
