#!/usr/bin/env bash
# Builds the two FMI hosts the slow tests run (docs/importing.md, "Hosts built from
# source"): OMSimulator and Reference-FMUs' fmusim, from git repositories a developer put
# in the cache folder once.  Nothing is fetched: a missing repository or commit stops the
# script with the command that gets it.
#
#   bash scripts/build-hosts.sh [omsimulator] [fmusim]      (default: both)
#
# The cache ($FORMATION_HOSTS_CACHE, default ~/.cache/formation-hosts):
#   git/OMSimulator.git, git/OMSimulator-3rdParty.git, git/Reference-FMUs.git
#                                       repositories (bare or not), e.g. git clone --mirror
#   src/<name>-<commit>/                the pinned commits, exported by this script
#   omsimulator/                        OMSimulator installed (bin/OMSimulator, the Python API)
#   fmusim/bin/fmusim                   fmusim
# Each install holds BUILT_FROM (the commits); a tool already built from them is kept.
set -euo pipefail

CACHE=${FORMATION_HOSTS_CACHE:-$HOME/.cache/formation-hosts}
OMS_COMMIT=acb56d9d9c8ecbe4408fcee0f2a548daf3d7573b        # OpenModelica/OMSimulator
OMS_3RDPARTY_COMMIT=1168b8e255c1d57563a5f90ae31df2ba62f3c676  # OpenModelica/OMSimulator-3rdParty
FMUSIM_COMMIT=c8d4e6d90fa14be49d7622badf30e38eebea5e0a     # modelica/Reference-FMUs (parent of 7b3fc08)
JOBS=${JOBS:-$(nproc)}

die() { echo "build-hosts: $*" >&2; exit 1; }

# export REPO COMMIT DEST [EXCLUDED PATH...]: the commit's tree in DEST (paths the build
# does not need may be left out: a mirror may lack their blobs).
export_commit() {
  local name=$1 commit=$2 dest=$3; shift 3
  local repo=$CACHE/git/$name.git
  [ -e "$repo" ] || die "no repository $repo; get it once with: git clone --mirror https://github.com/$(owner "$name")/$name.git $repo"
  git --git-dir="$repo" cat-file -e "$commit^{commit}" 2>/dev/null \
    || die "$repo has no commit $commit; update it with: git --git-dir=$repo fetch origin"
  [ -d "$dest" ] && return 0
  local excludes=() p
  for p in "$@"; do excludes+=(":(exclude)$p"); done
  mkdir -p "$dest.part"
  git --git-dir="$repo" archive "$commit" -- . "${excludes[@]}" | tar -x -C "$dest.part"
  mv "$dest.part" "$dest"
}
owner() { case $1 in Reference-FMUs) echo modelica ;; *) echo OpenModelica ;; esac; }

built_from() { [ -f "$1/BUILT_FROM" ] && [ "$(cat "$1/BUILT_FROM")" = "$2" ]; }

build_omsimulator() {
  local stamp="OMSimulator $OMS_COMMIT OMSimulator-3rdParty $OMS_3RDPARTY_COMMIT"
  local prefix=$CACHE/omsimulator
  if built_from "$prefix" "$stamp"; then echo "OMSimulator: built ($prefix)"; return; fi
  local src=$CACHE/src/OMSimulator-$OMS_COMMIT
  # testsuite/ is not built (OMS_ENABLE_TESTSUITE is off) and a mirror may lack its .mat files
  export_commit OMSimulator "$OMS_COMMIT" "$src" testsuite
  if [ ! -f "$src/3rdParty/CMakeLists.txt" ]; then
    rmdir "$src/3rdParty" 2>/dev/null || true
    export_commit OMSimulator-3rdParty "$OMS_3RDPARTY_COMMIT" "$src/3rdParty"
  fi
  local start=$SECONDS
  rm -rf "$prefix"
  cmake -S "$src" -B "$CACHE/build/omsimulator" -DCMAKE_INSTALL_PREFIX="$prefix" \
    -DCMAKE_BUILD_TYPE=Release
  nice -n 10 cmake --build "$CACHE/build/omsimulator" --target install -j "$JOBS"
  # the CLI looks for its schemas beside the program
  ln -sfn ../lib/x86_64-linux-gnu/OMSimulator/schema "$prefix/bin/schema"
  echo "$stamp" > "$prefix/BUILT_FROM"
  echo "OMSimulator: built in $((SECONDS - start)) s ($prefix)"
}

build_fmusim() {
  local stamp="Reference-FMUs $FMUSIM_COMMIT"
  local prefix=$CACHE/fmusim
  if built_from "$prefix" "$stamp"; then echo "fmusim: built ($prefix)"; return; fi
  local src=$CACHE/src/Reference-FMUs-$FMUSIM_COMMIT
  # fmusim-gui is not built and a mirror may lack its plotly bundle
  export_commit Reference-FMUs "$FMUSIM_COMMIT" "$src" fmusim-gui
  local missing="" pkg
  for pkg in libsundials-dev libminizip-dev libxml2-dev zlib1g-dev; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing="$missing $pkg"
  done
  [ -z "$missing" ] || die "fmusim needs Debian's$missing: apt-get install -y$missing"
  local start=$SECONDS
  rm -rf "$prefix"; mkdir -p "$prefix/bin"
  # fmusim's CMake project expects its own builds of CVODE, libxml2 and zlib; Debian's
  # SUNDIALS 6.4 lacks SUN_COMM_NULL (SUNDIALS 7), which is NULL there.
  local s=$src/fmusim
  # -w: fmusim's own const-correctness warnings (dozens) are not ours to fix
  ${CC:-gcc} -O2 -w -std=gnu99 -DSUN_COMM_NULL=NULL -DFMUSIM_VERSION= \
    -I "$s" -I "$src/include" -I /usr/include/libxml2 -I /usr/include/minizip \
    "$src"/src/FMI.c "$src"/src/FMI1.c "$src"/src/FMI2.c "$src"/src/FMI3.c \
    "$src"/src/structured_variable_name.yy.c "$src"/src/structured_variable_name.tab.c \
    "$s"/csv.c "$s"/FMIUtil.c "$s"/FMIEuler.c "$s"/FMICVode.c "$s"/FMIModelDescription.c \
    "$s"/FMIRecorder.c "$s"/FMIZip.c "$s"/FMISimulation.c "$s"/FMIStaticInput.c \
    "$s"/FMI1CSSimulation.c "$s"/FMI1MESimulation.c "$s"/FMI2CSSimulation.c \
    "$s"/FMI2MESimulation.c "$s"/FMI3CSSimulation.c "$s"/FMI3MESimulation.c \
    "$s"/fmusim.c "$s"/miniunzip.c \
    -o "$prefix/bin/fmusim" \
    -lsundials_cvode -lsundials_nvecserial -lxml2 -lminizip -lz -ldl -lm
  echo "$stamp" > "$prefix/BUILT_FROM"
  echo "fmusim: built in $((SECONDS - start)) s ($prefix/bin/fmusim)"
}

tools=("$@"); [ ${#tools[@]} -gt 0 ] || tools=(omsimulator fmusim)
for tool in "${tools[@]}"; do
  case $tool in
    omsimulator) build_omsimulator ;;
    fmusim) build_fmusim ;;
    *) die "unknown tool '$tool' (omsimulator, fmusim)" ;;
  esac
done
