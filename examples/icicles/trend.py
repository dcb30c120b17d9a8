"""``python examples/icicles/trend.py …``: colder air, more wind: the icicle scenes' growth-rate variants.

The measurement lives in the package, :mod:`glaze_ice.icicle_trend` (its tests and benchmarks import it from there);
this script is its command line, the same as ``python -m glaze_ice.icicle_trend …``.
"""

from glaze_ice.icicle_trend import main

if __name__ == "__main__":
    main()
