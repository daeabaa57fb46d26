#!/usr/bin/env bash
# cmake/fec.sh: the one entry point behind the README's quick start and CI (.ci/run).
#
#   bash cmake/fec.sh quickstart [-- ARGS]   install what is missing, build (release preset),
#                                            run the quickstart example with ARGS
#   bash cmake/fec.sh run [-- ARGS]          install what is missing, build (release preset),
#                                            run the end-to-end experiment (fec-experiment,
#                                            smoke preset, results in results/smoke); ARGS go
#                                            to it (e.g. -- --preset paper --out results/paper)
#   bash cmake/fec.sh test [--all] [-- ARGS] install what is missing (Chromium too, for the
#                                            results-page test), build (release preset),
#                                            run ctest: every test but those labelled `long`
#                                            (--all: those too); ARGS go to ctest
#   bash cmake/fec.sh bench [-- ARGS]        the same for the benchmarks (bench preset, with
#                                            libtorch side by side); ARGS go to each program
#   bash cmake/fec.sh fuzz [SECONDS]         install clang and libFuzzer, build the fuzz preset,
#                                            run each fuzz target for SECONDS (default 60) or
#                                            1,000,000 executions (tests/fuzz/run_fuzzers.sh)
#   bash cmake/fec.sh asan [-- ARGS]         the default test run under AddressSanitizer and
#                                            UndefinedBehaviorSanitizer (asan preset: clang, -O1)
#   bash cmake/fec.sh tsan [-- ARGS]         the threaded tests under ThreadSanitizer (tsan
#                                            preset: clang, LLVM's OpenMP with Archer)
#   bash cmake/fec.sh tidy                   clang-tidy (.clang-tidy) over every public header
#                                            (cmake/tidy_headers.cpp); any finding fails
#   bash cmake/fec.sh deps [--bench]         only install the missing Debian packages
#
# Each preset builds in build/<preset> (CMakePresets.json). Environment: FEC_JOBS (parallel
# jobs, default: all cores), FEC_SKIP_DEPS=1 (do not look at or install packages).
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

packages=(build-essential cmake ninja-build pkg-config git libeigen3-dev nlohmann-json3-dev
          libgtest-dev libgmock-dev libcli11-dev libstb-dev libcurl4-openssl-dev)
bench_packages=(libbenchmark-dev libtorch-dev libopenblas0-pthread)
test_packages=(chromium)
fuzz_packages=(clang libclang-rt-14-dev)
sanitizer_packages=(clang libclang-rt-14-dev libomp-14-dev)  # the asan and tsan presets
tidy_packages=(clang-tidy libomp-14-dev)
jobs=${FEC_JOBS:-$(nproc 2>/dev/null || echo 2)}

say() { printf 'fec.sh: %s\n' "$*" >&2; }
die() { say "$*"; exit 1; }

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "${BASH_SOURCE[0]}"; }

# Installs the packages among "$@" that dpkg does not list as installed; apt-get update runs
# only when something has to be installed.
install_missing() {
  [ "${FEC_SKIP_DEPS:-0}" = 1 ] && return 0
  if ! command -v dpkg-query >/dev/null; then
    say "not a Debian system: make sure these are installed: $*"
    return 0
  fi
  local missing=() p
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  say "installing: ${missing[*]}"
  local sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null ||
      die "need root to install ${missing[*]}: run as root, or install sudo, or: apt-get install ${missing[*]}"
    sudo=(sudo)
  fi
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
}

# configure <preset>: configures the preset; sets $build to its folder (binaryDir in
# CMakePresets.json: build/<preset>).
configure() {
  build=build/$1
  cmake --preset "$1"
}

# find_programs <folder> <name pattern>: the built executables under <folder>, sorted.
find_programs() {
  find "$1" -type f -name "$2" -perm -u+x -not -path '*/CMakeFiles/*' 2>/dev/null | sort
}

cmd_quickstart() {
  if [ "${1:-}" = "--" ]; then shift; fi
  install_missing "${packages[@]}"
  configure release
  ninja -C "$build" -t query fec_quickstart >/dev/null 2>&1 ||
    die "the quickstart example (target fec_quickstart, examples/) is not in this checkout yet"
  cmake --build --preset release --target fec_quickstart -j "$jobs"
  local exe=""
  IFS= read -r exe < <(find_programs "$build" fec_quickstart) || true
  [ -n "$exe" ] || die "fec_quickstart was built but its executable is not under $build"
  say "running $exe $*"
  "$exe" "$@"
}

cmd_run() {
  if [ "${1:-}" = "--" ]; then shift; fi
  install_missing "${packages[@]}"
  configure release
  cmake --build --preset release --target fec-experiment -j "$jobs"
  local exe=""
  IFS= read -r exe < <(find_programs "$build" fec-experiment) || true
  [ -n "$exe" ] || die "fec-experiment was built but its executable is not under $build"
  say "running $exe --preset smoke --out results/smoke $*"
  OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} "$exe" --preset smoke --out results/smoke "$@"
}

cmd_test() {
  local tests=release
  if [ "${1:-}" = "--all" ]; then tests=release-all; shift; fi
  if [ "${1:-}" = "--" ]; then shift; fi
  install_missing "${packages[@]}" "${test_packages[@]}"
  configure release
  cmake --build --preset release -j "$jobs"
  ctest --preset "$tests" -j "$jobs" "$@"
}

cmd_bench() {
  if [ "${1:-}" = "--" ]; then shift; fi
  install_missing "${packages[@]}" "${bench_packages[@]}"
  configure bench
  cmake --build --preset bench -j "$jobs"
  local programs=() exe
  while IFS= read -r exe; do programs+=("$exe"); done < <(find_programs "$build/benchmarks" 'fec_*_bench')
  [ ${#programs[@]} -gt 0 ] || die "no benchmark programs (fec_*_bench) were built under $build/benchmarks"
  # This workspace's environment pins OpenBLAS to its AVX2 kernel (OPENBLAS_CORETYPE, with
  # OPENBLAS_L2_SIZE), about half the AVX-512 kernel's speed: unset both for the benchmark
  # programs alone, so the anchor runs the kernel OpenBLAS picks for this CPU.
  for exe in "${programs[@]}"; do
    say "running $exe $*"
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "$exe" "$@"
  done
}

# sanitized <preset> [-- ARGS]: configures and builds the preset, then runs its test preset
# (ARGS go to ctest); the caller has installed what the preset needs.
sanitized() {
  local preset=$1
  shift
  if [ "${1:-}" = "--" ]; then shift; fi
  configure "$preset"
  cmake --build --preset "$preset" -j "$jobs"
  ctest --preset "$preset" -j "$jobs" "$@"
}

cmd_asan() {
  install_missing "${packages[@]}" "${test_packages[@]}" "${sanitizer_packages[@]}"
  sanitized asan "$@"
}

cmd_tsan() {
  install_missing "${packages[@]}" "${sanitizer_packages[@]}"
  sanitized tsan "$@"
}

cmd_tidy() {
  install_missing "${packages[@]}" "${tidy_packages[@]}"
  # shellcheck disable=SC2046  # pkg-config prints several flags
  clang-tidy --quiet cmake/tidy_headers.cpp -- -std=c++20 -I"$root/include" $(pkg-config --cflags eigen3) \
    -fopenmp -DFEC_HAS_OPENMP=1 -DFEC_HAS_CURL=1
  say "clang-tidy: no findings in include/fec"
}

cmd_fuzz() {
  install_missing "${packages[@]}" "${fuzz_packages[@]}"
  configure fuzz
  cmake --build --preset fuzz -j "$jobs"
  bash tests/fuzz/run_fuzzers.sh "$build" "${1:-60}"
}

command=${1:-help}
[ $# -gt 0 ] && shift
case "$command" in
  quickstart|run|test|bench|fuzz|asan|tsan|tidy)
    "cmd_$command" "$@"
    ;;
  deps)
    if [ "${1:-}" = "--bench" ]; then install_missing "${packages[@]}" "${bench_packages[@]}"
    else install_missing "${packages[@]}"; fi
    ;;
  help|-h|--help) usage ;;
  *) usage >&2; die "unknown command '$command'" ;;
esac
