"""Write a synthetic block with its truth (SPEC section 7 layout).

  sargeo simulate PRESET --out DIR [--seed N] [--blunders FRACTION] [--noise-px S]
                  [--error-model motion-compensation|basic]
                  [--images [--looks L] [--image-area-m M]] [--pixel-scale K] [--overwrite]

PRESET ``dengfeng`` is the paper's block (99 airborne X-band scenes in 6 east + 5 west strips;
its full-size images are 12 G pixels: --image-area-m renders a square at the centre);
``small`` is a 12-scene block for quick tests; ``pair`` two overlapping scenes (one east-,
one west-flying) small enough to render in a few seconds with --images. DIR/README.md
documents the error model. The block is built in a temporary folder beside DIR and renamed
when complete, so an interrupted run leaves no DIR that looks usable; an existing non-empty
DIR is refused unless --overwrite.
"""

from __future__ import annotations

from .common import log, non_negative_float, positive_float, positive_int, sigma


def add_arguments(p):
    p.add_argument("preset", metavar="PRESET", help="dengfeng, small or pair")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--blunders", type=non_negative_float, default=None,
                   help="fraction of measurements given 15-40 px blunders (default 0)")
    p.add_argument("--noise-px", type=sigma(100.0, "px", zero=True), default=None,
                   help="measurement noise sigma in px (default 0.5; at most 100)")
    p.add_argument("--error-model", choices=["motion-compensation", "basic"],
                   default="motion-compensation",
                   help="motion-compensation (default): each strip focused on a straight "
                        "reference track with its processing Doppler, the scenes deliver that "
                        "track and an annotated Doppler; basic: Range-Doppler along the true "
                        "track, the scenes deliver the POS (DIR/README.md has the magnitudes)")
    p.add_argument("--images", action="store_true",
                   help="render every scene's amplitude image (forward from radar pixels to the "
                        "DEM; a few M pixels/s: use the 'pair' preset for a quick look)")
    p.add_argument("--looks", type=positive_int, default=1,
                   help="speckle looks of rendered images (default 1)")
    p.add_argument("--pixel-scale", type=positive_int, default=1,
                   help="pixels this many times larger in both directions (same ground "
                        "coverage; dengfeng with 4: 1.24 m x 1.0 m pixels, 0.7 G pixels "
                        "for the 99 images)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing block that sargeo simulate wrote in DIR (a "
                        "folder of other files is refused)")
    p.add_argument("--image-area-m", type=positive_float, default=None,
                   help="with --images: render only the pixels that image a square of this "
                        "side at the block centre (zero elsewhere; scenes not seeing it get no "
                        "image), so that the full-size dengfeng block fits on disk")


def run(args) -> int:
    from sargeo.errors import InputError
    from pathlib import Path
    from sargeo.simulate import preset, scaled, simulate_block, write_block
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not args.overwrite:
        raise InputError(args.out, "--out", "a new or empty folder (or --overwrite)",
                         got="a file" if not out.is_dir() else "a folder with files")
    here = Path.cwd().resolve()
    if out.is_symlink() or out.resolve() in (here, *here.parents):
        # renaming '.' or an ancestor fails (EBUSY); replacing a link replaced the link
        raise InputError(args.out, "--out", "a new folder, or a block folder given by its own "
                         "path (not a symbolic link, the current folder or one above it)")
    if args.overwrite and out.exists() and _is_block(out):
        extra = sorted(p.name for p in out.iterdir() if p.name not in BLOCK_ENTRIES)
        if extra:        # files a user added to the block: never deleted
            raise InputError(args.out, "--overwrite", "a block holding only what sargeo "
                             "simulate writes (move these out first: "
                             + ", ".join(extra[:5]) + (" ..." if len(extra) > 5 else "") + ")",
                             got=f"{len(extra)} other entr{'y' if len(extra) == 1 else 'ies'}")
    if args.overwrite and out.exists() and not _is_block(out) and (
            not out.is_dir() or any(out.iterdir())):
        # --overwrite replaces a block this command wrote, never a folder of other files
        # (`--out sample_data --overwrite` deleted the repository's sample data)
        raise InputError(args.out, "--overwrite", "a block written by sargeo simulate "
                         "(scenes/ and truth/errors.json) to replace; other files are never "
                         "deleted: choose a new or empty folder",
                         got="a file" if not out.is_dir() else "a folder of other files")
    from .common import check_output_folder_name, check_writable_folder
    check_output_folder_name(args.out, "--out")
    check_writable_folder(out.parent if str(out.parent) else Path("."), "--out", args.out)
    kw = {"error_model": args.error_model}
    if args.blunders is not None:
        if not 0 <= args.blunders < 1:
            raise InputError("--blunders", "value", "a fraction in [0, 1)", got=args.blunders)
        kw["blunder_fraction"] = args.blunders
    if args.noise_px is not None:
        if not args.noise_px >= 0:
            raise InputError("--noise-px", "value", "a non-negative number", got=args.noise_px)
        kw["sigma_px"] = args.noise_px
    p = scaled(preset(args.preset, **kw), args.pixel_scale)
    log.info("simulating preset %s (seed %d)", p.name, args.seed)
    block = simulate_block(p, args.seed)
    images = None
    if args.images:
        from sargeo.simulate import render_images
        if args.image_area_m is not None and not args.image_area_m > 0:
            raise InputError("--image-area-m", "value", "a positive side in metres",
                             got=args.image_area_m)
        total = sum(s.image.lines * s.image.columns for s in block.scenes)
        if total > 2e9 and args.image_area_m is None:
            raise InputError("--images", "size", "at most 2 G pixels in all (about 8 GB of "
                             "images): add --image-area-m to render only a square of the "
                             "block", got=f"{total / 1e9:.1f} G pixels")
        log.info("rendering %d images (up to %.1f M pixels)", len(block.scenes), total / 1e6)
        images = render_images(block, looks=args.looks, area_m=args.image_area_m,
                               progress=lambda k, n: log.info("rendered %d of %d", k, n))
    _write_atomically(out, lambda tmp: write_block(block, tmp, images))
    log.info("%d scenes, %d points, %d measurements written to %s", len(block.scenes),
             len(block.point_ids), block.meas_point.size, args.out)
    return 0


#: what ``sargeo simulate`` writes at the top of a block folder (write_block, write_mixed_block)
BLOCK_ENTRIES = {"README.md", "scenes", "truth", "images", "dem.tif", "points.csv",
                 "measurements.csv", "gcp_layouts.json", "control.txt"}


def _is_block(folder) -> bool:
    """Whether ``folder`` is a block that ``sargeo simulate`` wrote (its scenes and its
    truth's injected errors are there)."""
    return (folder / "scenes").is_dir() and (folder / "truth" / "errors.json").is_file()


def _write_atomically(out, write):
    """Build the block in a hidden folder beside ``out``, then rename it into place (an
    existing ``out`` is replaced only once the new block is complete)."""
    import secrets
    import shutil
    import tempfile
    from pathlib import Path
    parent = out.parent if str(out.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)      # as every output of sargeo's commands
    # the name is chosen before the folder exists and the folder made inside the try, so
    # that a Ctrl-C at any moment (a loaded machine stretches every step) leaves no folder
    # behind; made with the permissions of any new folder (not mkdtemp's private 0700), so
    # that workers of another user on a shared file system can read the block
    tmp = None
    try:
        while True:
            tmp = parent / f".{out.name}.{secrets.token_hex(4)}"
            try:
                tmp.mkdir(mode=0o777)
                break
            except FileExistsError:
                continue
        write(tmp)
        from sargeo.errors import raise_if_interrupted
        raise_if_interrupted()       # a Ctrl-C swallowed on the way still commits nothing
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=parent))
            old.rmdir()
            out.rename(old) if out.is_dir() else out.unlink()
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
