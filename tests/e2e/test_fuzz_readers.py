"""The property tests of the readers of hostile input (tests/identify/test_fuzz_readers.py)
with the Hypothesis profile ``readers-e2e``: 2,000 examples per reader."""

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "_fuzz_readers_e2e", Path(__file__).resolve().parents[1] / "identify" / "test_fuzz_readers.py"
)
_fuzz = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fuzz)

globals().update(_fuzz.build("readers-e2e"))
