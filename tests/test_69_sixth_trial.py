"""What the sixth new-user trial found: a SIGKILL while a block wrote its scene COGs or its
mosaic left hidden temporary folders (with the overview levels' spill) that no later run
removed: their names lacked the host and process that the next run's clean-up looks for."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

from .test_69_fifth_trial import S, _job


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_killed_blocks_assembly_temporaries_are_removed_by_the_next_run(tmp_path,
                                                                          monkeypatch):
    import re

    from sargeo.io import cog_direct
    from sargeo.io.atomic import temp_prefix
    from sargeo.production import SerialExecutor, produce_block
    from sargeo.production.job import _safe
    # the folders the assembly of the scene COG and of the mosaic really work in
    seen = []
    init = cog_direct.CogBuilder.__init__

    def spy(self, layout, kinds, folder):
        seen.append(Path(folder))
        init(self, layout, kinds, folder)
    monkeypatch.setattr(cog_direct.CogBuilder, "__init__", spy)
    # tiles of whole COG blocks: the COGs are written from the tiles' blocks
    job = _job(tmp_path, S / "scene.json", S / "image.tif", S / "dem.tif", resolution=1.0,
               tile_size=512)
    out = tmp_path / "o"
    out.mkdir(parents=True, exist_ok=True)
    scene = f"{_safe(job.models[0].scene.id)}.tif"
    host, dead = socket.gethostname(), _dead_pid()
    # what the killed run's assembly left (its spill inside), and a run still going
    left = [out / f".{name}.sargeo-{host}-{dead}-k1ll3d" for name in (scene, "mosaic.tif")]
    for d in left:
        d.mkdir()
        (d / "levels.bin").write_bytes(b"\0" * 4096)
    live = out / f".{scene}.sargeo-{host}-{os.getpid()}-live"
    live.mkdir()
    produce_block(job, out, SerialExecutor(), mosaic_path=out / "mosaic.tif")
    assert not any(d.exists() for d in left)
    assert live.is_dir()
    # this run's own are named as the clean-up of a later run looks for them (its host,
    # its process), for both outputs
    assert len(seen) == 2, seen
    for folder, name in zip(seen, (scene, "mosaic.tif")):
        assert re.match(re.escape(f".{name}.sargeo-{host}-") + r"(\d+)-", folder.name), folder
        assert folder.name.startswith(temp_prefix(name)) and not folder.exists()
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".") and p != live) \
        == [".sargeo"]
