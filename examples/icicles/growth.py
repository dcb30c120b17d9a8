"""``python examples/icicles/growth.py …``: icicle growth from a run's snapshots.

The measurement lives in the package, :mod:`glaze_ice.icicle_growth` (its tests and benchmarks import it from there);
this script is its command line, the same as ``python -m glaze_ice.icicle_growth …``.
"""

from glaze_ice.icicle_growth import main

if __name__ == "__main__":
    main()
