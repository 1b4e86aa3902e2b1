import sys

from .ablation import main

sys.exit(main())
