"""``python examples/dam_break/plot_front.py …``: the dam break's surge front against Martin & Moyce (1952).

The measurement lives in the package, :mod:`glaze_flip.dam_break_front` (its test imports it from there); this
script is its command line, the same as ``python -m glaze_flip.dam_break_front …``.
"""

from glaze_flip.dam_break_front import main

if __name__ == "__main__":
    main()
