"""The Hydra configs, shipped with the package as ``nvsbench.configs``.

``CONFIG_DIR`` is an absolute path, so Hydra reads it as a folder from a console script, from
``python -m`` and from an installed wheel alike (a relative ``config_path`` is resolved against
the calling module, or as a Python package, depending on how the app was started).
"""

from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent
