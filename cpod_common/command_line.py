"""The argparse conventions of every cpod command and service: one-line errors, defaults shown in ``--help``.

- :class:`OneLineParser` ends a bad command line with one line naming the flag (exit 2), not the usage dump;
  subparsers inherit it.
- :class:`DefaultsFormatter` is argparse's ArgumentDefaultsHelpFormatter without the noise: it adds
  ``(default: X)`` to a flag's help unless the help already says its default or there is none to say (a
  default of None, whose value comes from an environment variable or is computed, says it in its own text).
"""

from __future__ import annotations

import argparse

EXIT_USAGE = 2  # bad flags, bad files


class DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default in (None, False, argparse.SUPPRESS) or not action.option_strings:
            return text
        return super()._get_help_string(action)


class VersionAction(argparse.Action):
    """``--version``: print ``version`` as it is (argparse's own action wraps it at the terminal width)."""

    def __init__(self, option_strings, version: str, dest=argparse.SUPPRESS, help="print the version and exit"):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)
        self.version = version

    def __call__(self, parser, namespace, values, option_string=None):
        print(self.version)
        parser.exit(0)


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: ...``, exit 2) and whose help shows the defaults."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")
