"""``python -m coupler``: the ``tdfrac`` command line."""

from coupler.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
