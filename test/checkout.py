"""Where the tests find the checkout they run from: one owner for the repository root."""

from pathlib import Path

#: the checkout (the folder holding package.xml, config/, test/)
ROOT = Path(__file__).resolve().parents[1]
#: the test data shipped with the checkout (flight logs, sample recordings)
DATA = ROOT / "test" / "data"
