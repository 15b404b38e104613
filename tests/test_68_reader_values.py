"""Layer 6e: the product readers check each physical quantity they read (frequencies,
sampling rates, intervals, spacings, near range, counts) where they read it. A product with one
element set to 0, NaN, inf or a negative value is an InputError naming the product file and
the element as the product names it, not a ZeroDivisionError (exit 1, "internal error") nor the
Scene's own "scene: image..." check (a new user's trial: each case is one element changed in a
copy of a fixture)."""

import json
import re
import shutil

import pytest

from sargeo.errors import InputError
from sargeo.io import read_scene
from sargeo_cli.main import main

from .conftest import ROOT, SHARED_FIXTURES

S1 = next((SHARED_FIXTURES / "sentinel1").glob(
    "S1A_S3_SLC*.SAFE/annotation/s1a-s3-slc-vv-*.xml"), None)
ICEYE = next((SHARED_FIXTURES / "commercial" / "iceye").glob("ICEYE_*.xml"), None)
CAPELLA = next((SHARED_FIXTURES / "commercial" / "capella").glob("CAPELLA_C11_SM_*.json"), None)
RCM = next((SHARED_FIXTURES / "commercial" / "rcm").glob("RCM*"), None)
TSX = next((SHARED_FIXTURES / "terrasar-x").glob("T*"), None)
SICD = next((SHARED_FIXTURES / "sicd").glob("S1B_IW_RAW_*.sicd.xml"), None)

II = "imageAnnotation/imageInformation/"
PI = "generalAnnotation/productInformation/"

# (reader, product fixture, the element as the reader names it, the tag to rewrite, the text
# after which its first occurrence is rewritten, the new value)
CASES = [
    ("s1", S1, PI + "radarFrequency", "radarFrequency", "<productInformation>", "0"),
    ("s1", S1, PI + "radarFrequency", "radarFrequency", "<productInformation>", "inf"),
    ("s1", S1, PI + "rangeSamplingRate", "rangeSamplingRate", "<productInformation>", "NaN"),
    ("s1", S1, II + "numberOfLines", "numberOfLines", "<imageInformation>", "0"),
    ("s1", S1, II + "numberOfLines", "numberOfLines", "<imageInformation>", "-5"),
    ("s1", S1, II + "slantRangeTime", "slantRangeTime", "<imageInformation>", "-5.27e-03"),
    ("s1", S1, II + "azimuthTimeInterval", "azimuthTimeInterval", "<imageInformation>", "0"),
    ("s1", S1, II + "azimuthTimeInterval", "azimuthTimeInterval", "<imageInformation>",
     "-5.19e-04"),
    ("iceye", ICEYE, "carrier_frequency", "carrier_frequency", "", "0"),
    ("iceye", ICEYE, "range_sampling_rate", "range_sampling_rate", "", "0"),
    ("iceye", ICEYE, "azimuth_time_interval", "azimuth_time_interval", "", "nan"),
    ("capella", CAPELLA, "collect.radar.center_frequency", None, None, 0),
    ("rcm", RCM, "sourceAttributes/radarParameters/radarCenterFrequency",
     "radarCenterFrequency", "", "0"),
    ("rcm", RCM, "imageReferenceAttributes/rasterAttributes/sampledPixelSpacingTime",
     "sampledPixelSpacingTime", "", "0"),
    ("tsx", TSX, "productSpecific/complexImageInfo/commonRSF", "commonRSF", "", "0"),
    ("sicd", SICD, "Grid.Row.SS", "SS", "", "NaN"),
    ("sicd", SICD, "Grid.Row.SS", "SS", "", "0"),
    ("sicd", SICD, "ImageData.NumRows", "NumRows", "", "-3"),
]


def _rewrite_xml(path, tag, after, value):
    text = path.read_text()
    start = text.index(after) if after else 0
    pat = re.compile(rf"(<{tag}(?:\s[^>]*)?>)([^<]*)(</{tag}>)")
    m = pat.search(text, start)
    assert m is not None, (path, tag)
    path.write_text(text[:m.start(2)] + value + text[m.end(2):])


def bad_copy(tmp_path, reader, fixture, tag, after, value):
    """A copy of the fixture product with one element rewritten; (what to read, the file
    that holds the element)."""
    if reader == "rcm":
        product = tmp_path / fixture.name
        shutil.copytree(fixture, product)
        xml = product / "metadata" / "product.xml"
    elif reader == "tsx":
        product = tmp_path / fixture.name
        shutil.copytree(fixture, product)
        xml = product = product / (fixture.name + ".xml")
    else:
        product = xml = tmp_path / fixture.name
        shutil.copy(fixture, product)
    if reader == "capella":
        data = json.loads(xml.read_text())
        data["collect"]["radar"]["center_frequency"] = value
        xml.write_text(json.dumps(data))
    else:
        _rewrite_xml(xml, tag, after, value)
    return product, xml


@pytest.mark.parametrize("reader, fixture, field, tag, after, value", CASES,
                         ids=[f"{c[0]}-{c[3] or c[2]}-{c[5]}" for c in CASES])
def test_a_bad_physical_value_names_the_product_file_and_element(tmp_path, reader, fixture,
                                                                 field, tag, after, value):
    if fixture is None:
        pytest.skip(f"no {reader} fixture")
    if reader == "sicd":
        pytest.importorskip("sarpy")
    product, xml = bad_copy(tmp_path, reader, fixture, tag, after, value)
    with pytest.raises(InputError) as err:
        read_scene(product)
    e = err.value
    assert e.source == str(xml), str(e)
    assert e.field == field, str(e)
    assert str(e).startswith(f"{xml}: {field}: expected "), str(e)
    assert "\n" not in str(e)


def test_the_cli_exits_2_with_one_line_naming_the_annotation(tmp_path, capsys):
    if S1 is None:
        pytest.skip("no Sentinel-1 fixture")
    product, xml = bad_copy(tmp_path, "s1", S1, "radarFrequency", "<productInformation>", "0")
    code = main(["project", str(product), "--to", "image", "--points",
                 str(ROOT / "sample_data" / "gcps.csv"), "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert str(xml) in lines[0] and PI + "radarFrequency" in lines[0], err
    assert "internal error" not in err and not (tmp_path / "o.csv").exists()


def test_read_scene_names_the_product_for_a_scene_check_a_reader_lets_through(tmp_path,
                                                                              monkeypatch):
    """The safety net of the dispatch: a Scene validation error ("scene: ...") raised while a
    reader builds its scene names the product file, the field kept."""
    if S1 is None:
        pytest.skip("no Sentinel-1 fixture")
    from sargeo.io import sentinel1

    def leaky(path):
        raise InputError("scene", "image.lines", "a positive integer", got=0)
    product = tmp_path / S1.name
    shutil.copy(S1, product)
    monkeypatch.setattr(sentinel1, "read_scene", leaky)
    with pytest.raises(InputError) as err:
        read_scene(product)
    assert str(err.value) == f"{product}: image.lines: expected a positive integer, got 0"
