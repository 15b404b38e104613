"""The ``sargeo`` command line (installed as the package ``sargeo_cli``)."""
