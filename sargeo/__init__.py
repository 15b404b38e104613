"""sargeo: rigorous SAR image positioning with the Range-Cocone-Doppler (RCD) model.

The package is layered: value types (:mod:`sargeo.scene`, :mod:`sargeo.orientation`), readers and
writers (:mod:`sargeo.io`), geometry kernels (:mod:`sargeo.kernels`), the four sensor models
(:mod:`sargeo.models`), and the workflows built on them (projection, single-image orientation).
"""

__version__ = "0.1.0"
