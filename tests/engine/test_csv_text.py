"""signals.csv's compiled formatter (cosim/engine/native/csv_text.c): the same bytes as Python's "%.17g"
for every double, in its fast range (exact 192-bit arithmetic) and outside it (snprintf), and the
same file from the Python formatter when the library is not built."""

import os
import subprocess
import sys
from decimal import Decimal

import numpy as np
import pytest

from cosim.engine import native_loop as native
from cosim.locations import SOURCE_TREE
from helpers import require_built


@pytest.fixture(autouse=True)
def _library_built(built_fmus):
    """The session's build has made the library (a skip decided at collection would come before it)."""
    require_built(native.LIBRARY)
    assert native.library() is not None


SPECIAL = [
    0.0,
    -0.0,
    np.inf,
    -np.inf,
    np.nan,
    -np.nan,
    5e-324,  # the smallest subnormal
    2.2250738585072014e-308,  # the smallest normal
    1.7976931348623157e308,  # the largest
    1e-39,  # the edges of the exact range
    1.0000000000000001e-39,
    1.7e38,
    1.8e38,
    0.1,
    0.6,
    1e-5,
    9.9999999999999991e-5,  # the switch to exponent notation
    1e-4,
    1e16,
    9.999999999999999e16,
    1e17,
    123456789012345678.0,
    2.0**-1022 * 3,
    2.0**60,
]


def python_text(block: np.ndarray) -> str:
    row = ",".join(["%.17g"] * block.shape[1]) + "\n"
    return (row * len(block)) % tuple(block.ravel().tolist())


def compiled_text(block: np.ndarray) -> str:
    return bytes(native.csv_rows(block)).decode()


def assert_same_text(values: np.ndarray, columns: int = 1) -> None:
    block = values.reshape(-1, columns)
    compiled, expected = compiled_text(block).splitlines(), python_text(block).splitlines()
    wrong = [(v, c, e) for v, c, e in zip(values.tolist(), compiled, expected) if c != e]
    assert len(compiled) == len(expected) and not wrong, wrong[:5]


def test_special_values_and_range_edges():
    assert_same_text(np.array(SPECIAL))


def test_random_bit_patterns():
    """Every exponent, sign and mantissa: nan and inf payloads, subnormals, the fast range."""
    bits = np.random.default_rng(20261215).integers(0, 2**64, 300_000, dtype=np.uint64, endpoint=False)
    assert_same_text(bits.view(np.float64))


def test_values_of_a_run_and_ties():
    """Signals' magnitudes over 90 decades, integers, and odd multiples of 2^-n, whose exact
    decimal expansions end in 5: some have 18 digits, a tie at the seventeenth (rounded to even)."""
    rng = np.random.default_rng(7)
    assert_same_text(rng.standard_normal(200_000) * 10.0 ** rng.integers(-45, 45, 200_000))
    integers = np.arange(-50_000, 50_000, dtype=np.float64)
    odd = np.arange(1, 4001, 2, dtype=np.float64)
    halves = np.concatenate([odd * 2.0**-n for n in range(15, 40)])
    ties = [x for x in halves.tolist() if len(Decimal(x).as_tuple().digits) == 18]
    assert len(ties) > 1000  # the case the rounding rule decides
    assert_same_text(np.concatenate([integers, integers * 1e-3, (2.0**53 + integers) * 16, halves]))


def test_rows_and_columns():
    block = np.random.default_rng(3).standard_normal((50, 7))
    assert compiled_text(block) == python_text(block)
    assert compiled_text(np.zeros((0, 7))) == ""


def test_csv_without_the_library_is_the_same_file(tmp_path):
    """With the library absent (MROBOT_NATIVE_LIB naming no file), write_csv falls back to
    Python's '%' and writes the same bytes."""
    from cosim.engine.observers import SampleChunk
    from cosim.results.stream import StreamRecorder, write_csv

    values = np.random.default_rng(5).standard_normal((300, 3)) * 10.0 ** np.arange(-20, 10, 10)
    values[0] = [np.nan, -0.0, np.inf]
    rec = StreamRecorder([("a", "x"), ("a", "y"), ("a", "z")], 1, tmp_path / "s.npy", row_time=0.5)
    rec.start(rec.columns, len(values), 0.5)
    rec.observe(SampleChunk(0, 0.5, tuple(rec.columns), values))
    rec.stop("complete")
    write_csv(tmp_path / "s.npy", tmp_path / "compiled.csv")
    script = "import sys; from cosim.results.stream import write_csv; write_csv(sys.argv[1], sys.argv[2])"
    env = {**os.environ, "MROBOT_NATIVE_LIB": str(tmp_path / "absent.so"), "PYTHONPATH": str(SOURCE_TREE)}
    subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "s.npy"), str(tmp_path / "python.csv")], env=env, check=True
    )
    assert (tmp_path / "compiled.csv").read_bytes() == (tmp_path / "python.csv").read_bytes()
