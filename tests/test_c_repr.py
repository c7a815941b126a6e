"""fmu_sources/native_fmi/shortest_repr.h, the native FMUs' formatter of doubles, against repr.

A small C program compiled against the header prints ``repr_real(x)`` (what the FMUs'
messages show) and ``repr_printf(x)`` (its fallback alone, for the doubles outside the
exact path) for each double it reads; both must be Python's ``repr`` to the byte.  The
runner's ``format_csv`` includes the same header (tests/test_output_format.py).
"""
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

HEADER_DIR = ROOT / "fmu_sources" / "native_fmi"
PROGRAM = r"""
#include <stdio.h>
#include "native.h"
#include "shortest_repr.h"
int main(void)
{
    double x;
    char a[REPR_SIZE], b[REPR_SIZE];
    while (fread(&x, sizeof x, 1, stdin) == 1) {
        repr_real(x, a);
        if (x == 0.0 || !finite_value(x)) {
            snprintf(b, sizeof b, "%s", a);    /* the fallback takes finite non-zero x only */
        } else {
            *repr_printf(x, b) = '\0';
        }
        printf("%s %s\n", a, b);
    }
    return 0;
}
"""


def doubles(n, seed=19):
    """Random bit patterns, every exponent, short decimals, powers, their neighbours, specials."""
    rng = np.random.default_rng(seed)
    with np.errstate(all="ignore"):
        parts = [np.frombuffer(rng.bytes(8 * n), np.float64),
                 rng.standard_normal(n) * 10.0 ** rng.integers(-320, 309, n),
                 rng.standard_normal(n), np.round(rng.standard_normal(n), 3),
                 2.0 ** np.arange(-1074, 1024), 10.0 ** np.arange(-323, 309),
                 np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 2.2250738585072014e-308,
                           1.7976931348623157e308, 1e16, 1e-5, 1e-4, 0.1, 0.5, 2.0 ** -33, 2.0 ** 51])]
        x = np.concatenate(parts)
        return np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])


#: The program once more with AddressSanitizer and UBSan: the text's copies in blocks of fixed
#: size stay within the REPR_SIZE chars of each buffer (a[] and b[] are exactly that).
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1")


@pytest.fixture(scope="module", params=["plain", "sanitized"])
def program(request, tmp_path_factory):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (gcc) on PATH")
    d = tmp_path_factory.mktemp("repr")
    (d / "repr.c").write_text(PROGRAM)
    flags = SANITIZE if request.param == "sanitized" else ("-O2",)
    subprocess.run([cc, "-std=c99", *flags, "-Wall", "-Wextra", "-Werror", "-pedantic",
                    "-I", str(HEADER_DIR), str(d / "repr.c"), "-o", str(d / "repr"), "-lm"],
                   check=True, capture_output=True, text=True)
    return d / "repr"


@pytest.mark.slow
def test_repr_real_and_its_fallback_write_what_python_repr_writes(program, repr_edges):
    """Random doubles and the algorithm's edge cases (tests/conftest.py: exact ties, powers of
    two, the layout's switches, subnormals)."""
    x = np.concatenate([doubles(6_000), repr_edges[0]])
    proc = subprocess.run([str(program)], input=x.tobytes(), capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr.decode()[-3000:]
    out = proc.stdout.decode().splitlines()
    assert len(out) == len(x)
    wrong = [(v, line) for v, line in zip(x.tolist(), out) if line != f"{v!r} {v!r}"]
    assert not wrong, f"{len(wrong)} of {len(x)} differ from repr, e.g. {wrong[:3]}"
