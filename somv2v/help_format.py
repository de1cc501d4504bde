"""argparse help that shows each default once: "(default: X)" is added only where the help text does not
already say what the default is, and never for a default of None (the help says what None means)."""
from __future__ import annotations

import argparse


class DefaultsOnceFormatter(argparse.ArgumentDefaultsHelpFormatter):
    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text.lower() or action.default is None or action.default is argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)
