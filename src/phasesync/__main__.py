"""``python -m phasesync``: the command-line interface."""

from ._entry import entry_point

if __name__ == "__main__":
    entry_point()
