"""Orthorectification throughput against its floor, and peak memory.

    python benchmarks/bench_ortho.py [--size 10000] [--memory-size 20000]

1. geometry: (line, column) per output pixel, in M pixels/s (pyproj + DEM + compiled Newton);
2. the whole `orthorectify` of a size x size output (from a 0.31 m x 0.25 m airborne scene over
   a DEM), in M pixels/s, next to its floor: cv2.remap of the same number of pixels plus an
   uncompressed GeoTIFF write of the same size; with each run's CPU (user, system), page
   faults and the share of the machine's CPU time its host took (a shared virtual machine);
3. peak resident memory of an ortho of memory-size x memory-size output pixels over the same
   image (most of that grid is outside the image: nodata), run in a child process so that the
   measurement is its own;
4. terrain-flattened gamma0 (--radiometry gamma0-rtc) against the plain ortho on the same
   rtc-size x rtc-size grid, same run;
5. (--codec-only) one block deflated by GDAL and by sargeo's own encoder.
"""

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_inputs(folder: Path, out_size: int, res: float):
    import rasterio
    from rasterio.transform import from_origin
    from sargeo import synthetic
    from sargeo.geodesy import from_ecef, transform_xy, utm_crs
    from sargeo.io.scene_json import write_scene
    from sargeo.sensors import SensorModel
    from sargeo.projection import image_to_ground
    extent = out_size * res
    lines = int(extent / 0.31) + 200
    cols = int(extent / 0.25) + 200
    sc = synthetic.airborne_scene(lines=lines, columns=cols, doppler_hz=(-322.0,),
                                  near_range_m=3000.0, heading_deg=0.0)
    centre = image_to_ground(SensorModel(sc, "rd"), [lines / 2], [cols / 2], height=330.0).ecef
    lon, lat, _ = from_ecef(centre)
    crs = utm_crs(lon[0], lat[0])
    x0, y0 = transform_xy(lon, lat, "EPSG:4326", crs)
    n = int(extent * 1.6 / 10) + 10
    tr = from_origin(float(x0[0]) - n * 5, float(y0[0]) + n * 5, 10.0, 10.0)
    xx, yy = np.meshgrid(np.arange(n) * 10.0, np.arange(n) * 10.0)
    h = 330 + 40 * np.sin(xx / 400.0) * np.cos(yy / 300.0)
    with rasterio.open(folder / "dem.tif", "w", driver="GTiff", width=n, height=n, count=1,
                       dtype="float32", crs=crs.to_wkt(), transform=tr) as ds:
        ds.write(h[None].astype(np.float32))
    rng = np.random.default_rng(0)
    with rasterio.open(folder / "img.tif", "w", driver="GTiff", width=cols, height=lines,
                       count=1, dtype="float32", tiled=True, blockxsize=512,
                       blockysize=512) as ds:
        for r0 in range(0, lines, 2048):
            rows = min(2048, lines - r0)
            ds.write(rng.random((1, rows, cols), dtype=np.float32),
                     window=rasterio.windows.Window(0, r0, cols, rows))
    write_scene(folder / "scene.json", sc)
    return sc, crs, (float(x0[0]), float(y0[0]))


def run_ortho(folder: Path, out_size: int, res: float, out: Path, compress="deflate",
              tile_size=None):
    from sargeo.io.raster import read_dem
    from sargeo.io.scene_json import read_scene
    from sargeo.sensors import SensorModel
    from sargeo.geocode import output_grid
    from sargeo.production import orthorectify
    sc = read_scene(folder / "scene.json")
    model = SensorModel(sc, "rcd")
    dem = read_dem(folder / "dem.tif")
    full = output_grid(model, dem, res)
    cx = full.transform.c + full.width * res / 2
    cy = full.transform.f - full.height * res / 2
    half = out_size * res / 2
    grid = output_grid(model, dem, res, full.crs, (cx - half, cy - half, cx + half, cy + half))
    t0 = time.perf_counter()
    extra = {} if tile_size is None else {"tile_size": tile_size}
    orthorectify(model, folder / "img.tif", dem, grid, out, compress=compress, **extra)
    return grid, time.perf_counter() - t0


def rtc_part(folder, a, read_scene, SensorModel, dem, output_grid):
    """gamma0-rtc against the plain ortho on the same rtc-size square grid, same run."""
    from dataclasses import replace as dc_replace
    from sargeo.ortho import OrthoOptions
    from sargeo.production import single_scene_ortho
    from sargeo.calibration import Calibration
    sc = read_scene(folder / "scene.json")
    m = SensorModel(dc_replace(sc, calibration=Calibration("constant")), "rcd")
    full = output_grid(m, dem, a.res)
    cx = full.transform.c + full.width * a.res / 2
    cy = full.transform.f - full.height * a.res / 2
    half = a.rtc_size * a.res / 2
    g4 = output_grid(m, dem, a.res, full.crs, (cx - half, cy - half, cx + half, cy + half))
    times = {"dn": [], "gamma0-rtc": []}
    for q in ("dn", "gamma0-rtc") * (a.rtc_repeat + 1):      # the first pair warms up
        t0 = time.perf_counter()
        single_scene_ortho(m, folder / "img.tif", dem, g4, folder / f"{q}.tif",
                           OrthoOptions(radiometry=q), {})
        times[q].append(time.perf_counter() - t0)
    rtc, dn = times["gamma0-rtc"][1:], times["dn"][1:]
    pairs = " ".join(f"{r / d:.2f}" for r, d in zip(rtc, dn))
    print(f"gamma0-rtc {g4.width} x {g4.height}: best {min(rtc):.2f} s vs plain best "
          f"{min(dn):.2f} s ({min(rtc) / min(dn):.2f}x); run by run {pairs}")


def floor_rates(folder: Path, width: int, height: int):
    """(cv2.remap of random maps, uncompressed tiled GeoTIFF write of width x height) in
    pixels/s: the floor of an ortho."""
    import cv2
    import rasterio
    src = np.random.default_rng(0).random((4096, 4096), dtype=np.float32)
    mx = np.random.default_rng(1).uniform(0, 4095, (4096, 4096)).astype(np.float32)
    my = np.random.default_rng(2).uniform(0, 4095, (4096, 4096)).astype(np.float32)
    t0 = time.perf_counter()
    cv2.remap(src, mx, my, cv2.INTER_LINEAR)
    remap_rate = mx.size / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    with rasterio.open(folder / "raw.tif", "w", driver="GTiff", width=width,
                       height=height, count=1, dtype="float32", tiled=True) as ds:
        block = np.zeros((2048, width), np.float32)
        for r0 in range(0, height, 2048):
            rows = min(2048, height - r0)
            ds.write(block[None, :rows], window=rasterio.windows.Window(0, r0, width, rows))
    write_rate = width * height / (time.perf_counter() - t0)
    return remap_rate, write_rate


def _steal():
    """(steal, total) jiffies of /proc/stat (the CPU time a virtual machine's host took from
    it), None where there is no such file."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (v[7] if len(v) > 7 else 0), sum(v)


def whole_vs_floor(folder: Path, a):
    """Part 2: the whole ortho (deflate) and its floor, ``--repeat`` times in turn; prints
    each run and the best of each; returns (grid, best seconds, pixels, best floor)."""
    runs = []
    for k in range(a.repeat):
        import os
        load = os.getloadavg()[0]
        cpu0, faults0, steal0 = os.times(), resource.getrusage(resource.RUSAGE_SELF), _steal()
        g2, dt = run_ortho(folder, a.size, a.res, folder / "o.tif", tile_size=a.tile_size)
        cpu1, faults1, steal1 = os.times(), resource.getrusage(resource.RUSAGE_SELF), _steal()
        npx = g2.width * g2.height
        remap_rate, write_rate = floor_rates(folder, g2.width, g2.height)
        floor = 1.0 / (1.0 / remap_rate + 1.0 / write_rate)
        runs.append((dt, floor))
        print(f"ortho {g2.width} x {g2.height} (deflate; load {load:.1f}): {dt:.1f} s = "
              f"{npx / dt / 1e6:.2f} M pixels/s; floor (cv2.remap {remap_rate / 1e6:.0f} M/s "
              f"+ uncompressed write {write_rate / 1e6:.0f} M/s) {floor / 1e6:.0f} M pixels/s;"
              f" ratio {floor / (npx / dt):.1f}x")
        steal = ("" if steal0 is None else
                 f", {100 * (steal1[0] - steal0[0]) / max(steal1[1] - steal0[1], 1):.0f} % of "
                 "the machine's CPU time taken by its host")
        print(f"  its CPU: user {cpu1.user - cpu0.user:.2f} s, system "
              f"{cpu1.system - cpu0.system:.2f} s, {faults1.ru_minflt - faults0.ru_minflt} "
              f"page faults{steal}")
    if a.repeat > 1:
        dt, floor = min(r[0] for r in runs), max(r[1] for r in runs)
        print(f"best of {a.repeat}: ortho {dt:.1f} s = {npx / dt / 1e6:.2f} M pixels/s, floor "
              f"{floor / 1e6:.0f} M pixels/s; ratio {floor / (npx / dt):.1f}x (run by run "
              + " ".join(f"{f / (npx / d):.1f}x" for d, f in runs) + ")")
    return g2, min(r[0] for r in runs), npx, max(r[1] for r in runs)


def codec_part(repeat: int = 40):
    """Part 5: one 512 x 512 float32 block (speckled power, a NaN margin) deflated with the
    float predictor by GDAL (libdeflate level 1, in memory) and by sargeo's own encoder
    (cog_direct.encode_blocks: the predictor kernel + ISA-L level 1), ms per block and the
    ratio, best of ``repeat``."""
    import io
    import warnings

    from rasterio.io import MemoryFile
    from sargeo.io import cog_direct, tiff
    lay = cog_direct.layout_for(10000, 10000, 1, "deflate")
    d = np.random.default_rng(0).gamma(1.0, 1.0, (1, 512, 512)).astype(np.float32)
    d[:, :, :40] = np.nan

    def gdal():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with MemoryFile() as mf:
                with mf.open(**lay.profile(512, 512, 1)) as ds:
                    ds.write(d)
                buf = mf.read()
        off, cnt = tiff.tile_index(tiff.read_ifds(io.BytesIO(buf))[0])
        return [buf[int(off[0]):int(off[0]) + int(cnt[0])]]

    for name, fn in (("GDAL", gdal), ("sargeo", lambda: cog_direct.encode_blocks(d, lay))):
        fn()
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            n = len(fn()[0])
            best = min(best, time.perf_counter() - t0)
        print(f"deflate + float predictor, 512 x 512 float32 block, {name}: {best * 1e3:.2f} ms, "
              f"ratio {n / d.nbytes:.3f}")


def positive_int(text):
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text}")
    return n


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=10000)
    ap.add_argument("--memory-size", type=int, default=20000)
    ap.add_argument("--res", type=float, default=0.5)
    ap.add_argument("--rtc-size", type=int, default=3000)
    ap.add_argument("--rtc-repeat", type=positive_int, default=3,
                    help="timed gamma0-rtc / plain pairs (after one warm-up pair)")
    ap.add_argument("--rtc-only", action="store_true",
                    help="only part 4 (gamma0-rtc against the plain ortho)")
    ap.add_argument("--whole-only", action="store_true",
                    help="only part 2 (the whole ortho against its floor, deflate)")
    ap.add_argument("--tile-size", type=positive_int, default=None,
                    help="part 2 with tiles of this side (default: the single-scene ortho's, "
                         "1024 px; 512 was the default before)")
    ap.add_argument("--repeat", type=positive_int, default=1,
                    help="part 2 this many times, ortho and floor in turn (best of each)")
    ap.add_argument("--codec-only", action="store_true",
                    help="only part 5 (a block deflated by GDAL and by sargeo's own encoder)")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.codec_only:
        return codec_part()
    if a.child:
        folder, size = Path(a.child[0]), int(a.child[1])
        grid, dt = run_ortho(folder, size, a.res, folder / "mem.tif")
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"{grid.width} x {grid.height} output: {dt:.1f} s, peak RSS {rss:.0f} MB")
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        make_inputs(folder, a.rtc_size + 1000 if a.rtc_only else a.size, a.res)
        print(f"inputs made in {time.perf_counter() - t0:.1f} s")
        if a.rtc_only:
            from sargeo.io.raster import read_dem
            from sargeo.io.scene_json import read_scene
            from sargeo.sensors import SensorModel
            from sargeo.geocode import output_grid
            rtc_part(folder, a, read_scene, SensorModel, read_dem(folder / "dem.tif"),
                     output_grid)
            return
        if a.whole_only:
            return whole_vs_floor(folder, a)
        # 1. geometry alone on a 2000 x 2000 block
        from sargeo.io.raster import read_dem
        from sargeo.io.scene_json import read_scene
        from sargeo.sensors import SensorModel
        from sargeo.geocode import Tile, geocode_tile, output_grid
        model = SensorModel(read_scene(folder / "scene.json"), "rcd")
        dem = read_dem(folder / "dem.tif")
        grid = output_grid(model, dem, a.res)
        tile = Tile(grid.height // 2 - 1000, grid.width // 2 - 1000, 2000, 2000)
        geocode_tile(model, grid, Tile(0, 0, 8, 8), dem)
        t0 = time.perf_counter()
        line, col, _ = geocode_tile(model, grid, tile, dem)
        dt = time.perf_counter() - t0
        print(f"geometry, exact at every pixel: {4e6 / dt / 1e6:.2f} M output pixels/s "
              f"({np.isfinite(line).mean() * 100:.0f} % inside the image)")
        from sargeo.geocode import geocode_tile_fast
        rates, errs = [], []
        for r0 in range(0, 2000, 500):
            for c0 in range(0, 2000, 500):
                t = Tile(tile.row0 + r0, tile.col0 + c0, 500, 500)
                t0 = time.perf_counter()
                fl, fc, err = geocode_tile_fast(model, grid, t, dem)
                rates.append(time.perf_counter() - t0)
                errs.append(err)
        print(f"geometry, interpolated and checked: {4e6 / sum(rates) / 1e6:.2f} M output "
              f"pixels/s, largest checked error {max(errs):.4f} px")
        # 2. whole ortho vs the floor
        g2, dt, npx, floor = whole_vs_floor(folder, a)
        g3, dt3 = run_ortho(folder, a.size, a.res, folder / "z.tif", compress="zstd")
        print(f"ortho {g3.width} x {g3.height} (zstd): {dt3:.1f} s = {npx / dt3 / 1e6:.2f} M "
              f"pixels/s; ratio to the floor {floor / (npx / dt3):.1f}x")
        # 4. gamma0-rtc against the plain ortho, same grid
        rtc_part(folder, a, read_scene, SensorModel, dem, output_grid)
        # 3. memory in a child process
        r = subprocess.run([sys.executable, __file__, "--res", str(a.res), "--child", str(folder),
                            str(a.memory_size)], capture_output=True, text=True)
        print("memory:", r.stdout.strip() or r.stderr.strip()[-300:])


if __name__ == "__main__":
    main()
