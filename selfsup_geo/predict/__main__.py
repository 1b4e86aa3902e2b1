"""``python -m selfsup_geo.predict ckpt_path=.. input=.. output=..``"""

from .cli import main

if __name__ == "__main__":
    main()
