"""``python -m nodes CONFIG NODE_ID [--run-dir DIR] [-v]``: run one node of a pipeline (the
launcher starts every child process this way)."""
import sys

from nodes import KINDS
from streamer.runtime.entry import main

sys.exit(main(None, KINDS))
