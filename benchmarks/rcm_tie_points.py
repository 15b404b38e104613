"""RCM products against their own truth: every ``imageTiePoint`` of each product.xml
(latitude, longitude, height) projected to (line, pixel) with the rd model, and the range of
the differences in lines and pixels.

    python benchmarks/rcm_tie_points.py PRODUCT_FOLDER_OR_XML [...]

(the fixture: ../shared/fixtures/commercial/rcm/*; its check is in
tests/test_26_commercial.py -k rcm)
"""

import argparse

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("products", nargs="+")
    a = ap.parse_args()
    from sargeo.geodesy import to_ecef
    from sargeo.io import rcm, read_scene
    from sargeo.sensors import make_model
    for p in a.products:
        scene = read_scene(p)
        doc = rcm.RcmDoc(scene.source)
        tps = doc.root.findall("imageReferenceAttributes/geographicInformation/"
                               "geolocationGrid/imageTiePoint")
        g = lambda k: np.array([float(t.find(k).text) for t in tps])  # noqa: E731
        ecef = to_ecef(g("geodeticCoordinate/longitude"), g("geodeticCoordinate/latitude"),
                       g("geodeticCoordinate/height"))
        proj = make_model(scene, "rd").ground_to_image(ecef)
        dl = proj.line - g("imageCoordinate/line")
        dc = proj.column - g("imageCoordinate/pixel")
        print(f"{scene.id}: {len(tps)} tie points; lines {dl.min():+.4f} .. {dl.max():+.4f} px "
              f"(spread {np.ptp(dl):.3f}), pixels {dc.min():+.4f} .. {dc.max():+.4f} px")


if __name__ == "__main__":
    main()
