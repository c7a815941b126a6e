# Sourced by scripts/test.sh and scripts/run-paper.sh: system packages and a virtual environment.
# ecos (ecospy) needs Debian's libtbb12.
if ! ldconfig -p 2>/dev/null | grep -q 'libtbb\.so\.12'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && apt-get install -y -qq libtbb12 >/dev/null) \
      || echo "warning: could not install libtbb12 (ecos tests will fail)" >&2
  else
    echo "warning: libtbb12 missing; install it with: sudo apt-get install -y libtbb12" >&2
  fi
fi
# Use the active virtual environment, else make/use ./.venv
if [ -z "${VIRTUAL_ENV:-}" ]; then
  [ -x .venv/bin/python ] || python3 -m venv .venv
  . .venv/bin/activate
fi
# ecos's command-line program (a non-Python host) runs our FMUs only with libpython
# preloaded: the venv Python's own shared library, else Debian's libpythonX.Y.
PYV=$(python -c 'import sys; print("%d.%d" % sys.version_info[:2])')
HAS_LIBPY=$(python -c 'import os, sysconfig as s; p = os.path.join(s.get_config_var("LIBDIR") or "", s.get_config_var("LDLIBRARY") or ""); print(int(bool(s.get_config_var("Py_ENABLE_SHARED")) and os.path.isfile(p)))')
if [ "$HAS_LIBPY" != 1 ] && ! ldconfig -p 2>/dev/null | grep -q "libpython$PYV\.so"; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && apt-get install -y -qq "libpython$PYV" >/dev/null) \
      || echo "warning: could not install libpython$PYV (the ecos command-line test will fail)" >&2
  else
    echo "warning: no libpython$PYV shared library; install it with: sudo apt-get install -y libpython$PYV" >&2
  fi
fi
# The build compiles the FMUs' wrapper library (native/pythonfmu-export) with cmake and g++
# against this Python's headers, and the native C FMUs (formation build --native) with gcc;
# tests/test_clean_exit.py and tests/test_native_host.py run valgrind, tests/test_native.py
# compiles the native FMUs' sources with fmpy's CMake project.
NEED=""
for tool in cmake:cmake g++:g++ gcc:gcc valgrind:valgrind; do
  command -v "${tool%%:*}" >/dev/null || NEED="$NEED ${tool#*:}"
done
if ! python -c 'import os, sys, sysconfig as s; sys.exit(not os.path.isfile(os.path.join(s.get_paths()["include"], "Python.h")))'; then
  NEED="$NEED libpython$PYV-dev"
fi
if [ -n "$NEED" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && apt-get install -y -qq $NEED >/dev/null) \
      || echo "warning: could not install$NEED (the FMU build or the valgrind test will fail)" >&2
  else
    echo "warning: missing$NEED; install with: sudo apt-get install -y$NEED" >&2
  fi
fi
# The native FMUs' other platforms (docs/native.md): win64 with mingw-w64, tested under wine64;
# aarch64-linux with Debian's cross gcc, tested under qemu-aarch64.  Installing all five took
# 44 s here (apt-get update included; `time apt-get install ...`, 2026-12-19).
CROSS=""
command -v x86_64-w64-mingw32-gcc >/dev/null || CROSS="$CROSS gcc-mingw-w64-x86-64-win32"
{ command -v wine64 >/dev/null || [ -x /usr/lib/wine/wine64 ]; } || CROSS="$CROSS wine64"
command -v aarch64-linux-gnu-gcc >/dev/null || CROSS="$CROSS gcc-aarch64-linux-gnu"
[ -f /usr/aarch64-linux-gnu/include/stdio.h ] || CROSS="$CROSS libc6-dev-arm64-cross"
command -v qemu-aarch64 >/dev/null || CROSS="$CROSS qemu-user"
if [ -n "$CROSS" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    t0=$(date +%s)
    if apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $CROSS >/dev/null; then
      echo "installed$CROSS in $(( $(date +%s) - t0 )) s" >&2
    else
      echo "warning: could not install$CROSS (no win64/aarch64 binaries; their tests skip)" >&2
    fi
  else
    echo "warning: missing$CROSS (no win64/aarch64 binaries); install with: sudo apt-get install --no-install-recommends$CROSS" >&2
  fi
fi
# tests/test_view.py and docs/make_view_screenshot.py drive Debian's chromium headless through
# playwright with /usr/bin/chromium as its executable (playwright's own browser download cannot
# reach its host here, and is not needed).  Bounded: 15 min at most, else one warning line and
# the browser tests skip saying why.
if ! command -v chromium >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    t0=$(date +%s)
    if timeout 300 apt-get update -qq >/dev/null 2>&1 \
        && DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq chromium fonts-dejavu-core >/dev/null 2>&1; then
      echo "installed chromium in $(( $(date +%s) - t0 )) s" >&2
    else
      echo "warning: could not install chromium (the browser tests of tests/test_view.py skip)" >&2
    fi
  else
    echo "warning: chromium missing (the browser tests of tests/test_view.py skip); install it with: sudo apt-get install -y chromium" >&2
  fi
fi
python -m pip install -q --upgrade pip
