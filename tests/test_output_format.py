"""The CSV's numbers: the compiled formatter (``_steploop.format_csv``) writes what ``repr`` writes.

The exact path (2**-33 <= |x| < 2**51, after Schubfach) and its fallback to
CPython's own ``PyOS_double_to_string`` against ``repr``, on random bit patterns
(every magnitude), random values in the CSV's range, values with few digits, and
the edges: powers of two and ten and their neighbours, the ends of the exact
path, zeros, infinities, NaN, subnormals, and the algorithm's (tests/conftest.py's
``repr_edges``: exact ties, the layout's switches).  Then whole chunks, and the
CSV written by the sink's thread against the CSV written without it.
"""
import math

import numpy as np
import pytest

from formation_fmu.cosim import compiled
from formation_fmu.cosim.sinks import CsvSink, compiled_format, format_rows

pytestmark = pytest.mark.skipif(not compiled.available(), reason="the extension was not built")


@pytest.fixture(scope="module")
def steploop():
    import formation_fmu.cosim._steploop as module
    return module


def _edges():
    out = [0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, -5e-324, 2.2250738585072014e-308,
           1.7976931348623157e308, 0.1, 0.2, 0.3, 1 / 3, 2 / 3, 1e-10, 1e17, 1e16, 1e15, 1e-4,
           1e-5, 123456789012345678.0, 9007199254740993.0, 4.35e-4, 1.39e-05]
    for p in range(-40, 60):
        out.append(2.0 ** p)
    for p in range(-12, 19):
        out.append(10.0 ** p)
    neighbours = []
    for x in out:
        if math.isfinite(x) and x:
            neighbours += [math.nextafter(x, math.inf), math.nextafter(x, -math.inf)]
    out += neighbours
    return out + [-x for x in out]


def _cases():
    rng = np.random.default_rng(20261216)
    bits = rng.integers(0, 2 ** 64, 200_000, dtype=np.uint64).view(np.float64)
    ranged = rng.standard_normal(200_000) * 10.0 ** rng.integers(-11, 18, 200_000)
    short = rng.integers(0, 2 ** 20, 100_000).astype(float) * 2.0 ** rng.integers(-60, 40, 100_000)
    decimal = rng.integers(1, 10 ** 6, 50_000) / 10.0 ** rng.integers(0, 12, 50_000)
    return {"edges": np.array(_edges()), "bits": bits, "csv range": ranged, "few bits": short,
            "few decimals": decimal}


@pytest.mark.parametrize("name, values", list(_cases().items()))
def test_every_double_as_repr_writes_it(steploop, name, values):
    bad = [(v, steploop.repr_double(v)) for v in values.tolist()
           if steploop.repr_double(v) != repr(v)]
    assert not bad, bad[:5]


def test_the_edges_of_the_algorithm_as_repr_writes_them(steploop, repr_edges):
    """Powers of two, the ends of the exact path, subnormals, the extremes, the neighbours of the
    powers of ten where repr's layout switches, exact ties (tests/conftest.py): one by one and
    as CSV rows."""
    values, ties = repr_edges
    assert ties >= 100 and len(values) > 100_000
    bad = [(v, steploop.repr_double(v)) for v in values.tolist()
           if steploop.repr_double(v) != repr(v)]
    assert not bad, bad[:5]
    block = values[:len(values) // 6 * 6].reshape(-1, 6)
    assert compiled_format()(block) == format_rows(block)


def test_the_exact_path_takes_the_csv_range(steploop, repr_edges):
    """Every number in 2**-33 <= |x| < 2**51 goes the exact way, ties too, not the fallback."""
    values = np.concatenate([_cases()["csv range"], repr_edges[0]])
    inside = values[(np.abs(values) >= 2.0 ** -33) & (np.abs(values) < 2.0 ** 51)]
    fast = sum(steploop.shortest(v) is not None for v in inside.tolist())
    assert fast == len(inside) and len(inside) > 100_000
    for outside in (0.0, 1e-300, math.nextafter(2.0 ** -33, 0), 2.0 ** 51, math.inf):
        assert steploop.shortest(outside) is None


@pytest.mark.parametrize("width", [1, 7, 58])
def test_chunks_as_format_rows(width):
    rng = np.random.default_rng(width)
    block = rng.standard_normal((999, width)) * 10.0 ** rng.integers(-12, 20, (999, width))
    block[::13, 0] = 0.0
    block[5, -1] = math.nan
    assert compiled_format()(block) == format_rows(block)


def test_threaded_sink_writes_the_same_file(tmp_path):
    rng = np.random.default_rng(7)
    names = ["time", "a,b", "c"]
    chunks = [rng.standard_normal((n, 3)) for n in (1001, 1000, 17, 0, 1000)]
    files = []
    for thread in (False, True):
        sink = CsvSink(tmp_path / f"t{thread}.csv", names, thread=thread)
        assert (sink.pool is not None) == thread
        for c in chunks:
            sink.write(c)
        sink.close()
        assert sink.kept == 3018
        files.append((tmp_path / f"t{thread}.csv").read_bytes())
    assert files[0] == files[1]
    assert files[0].startswith(b'time,"a,b",c\n') and files[0].count(b"\n") == 3019
