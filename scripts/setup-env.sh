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
python -m pip install -q --upgrade pip
