"""``python -m selfsup_geo.data.synthetic --preview out.png [--n 4 --height --width --seed --split]``."""

from .preview import main

main()
