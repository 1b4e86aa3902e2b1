"""``python -m selfsup_geo.export ckpt_path=... format=onnx|torchscript``"""

from .cli import main

if __name__ == "__main__":
    main()
