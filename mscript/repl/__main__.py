"""``python -m mscript.repl [--robot NAME] [FILE]`` (the same as ``mscript repl``)."""

import argparse
import sys

from mscript.errors import MscriptError
from mscript.repl.command import add_arguments, run

parser = argparse.ArgumentParser(prog="mscript repl", description="Compose motions live.")
add_arguments(parser)
try:
    sys.exit(run(parser.parse_args()))
except MscriptError as exc:
    print(exc.render(), file=sys.stderr)
    sys.exit(1)
