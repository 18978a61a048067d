"""Thin entry: ``python app.py [--session DIR] [--host H] [--port P]`` opens the app (default: sessions/demo)."""

import sys

from radarviz.cli import main

if __name__ == "__main__":
    sys.exit(main(["serve", *sys.argv[1:]]))
