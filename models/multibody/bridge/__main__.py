"""``python -m crocas.models.multibody.bridge``: build (or find) the bridge program and print its path."""

import logging

from . import build_executable

logging.basicConfig(level=logging.INFO, format="%(message)s")
print(build_executable())
