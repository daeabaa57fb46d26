# Warning flags and the language mode for fec's own programs (tests, examples, benchmarks):
# ISO C++20 without GNU extensions (-std=c++20, not gnu++20), -Wall -Wextra -Wpedantic.
#
# They are set in the fec source tree's directory scope, so they reach only the targets
# defined below it; the fec::fec INTERFACE target carries no flags, and a project that
# consumes fec (installed, add_subdirectory or FetchContent) keeps its own.
set(CMAKE_CXX_EXTENSIONS OFF)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  add_compile_options(-Wall -Wextra -Wpedantic)
  if(FEC_WARNINGS_AS_ERRORS)
    add_compile_options(-Werror)
  endif()
elseif(MSVC)
  add_compile_options(/W4 /permissive-)
  if(FEC_WARNINGS_AS_ERRORS)
    add_compile_options(/WX)
  endif()
endif()

# FEC_NATIVE_ARCH: compile fec's own programs (tests, examples, benchmarks) for this machine's
# CPU (AVX2/FMA/AVX-512), as libtorch's kernels are (it dispatches at run time). The release
# and bench presets turn it on; a consumer's build of fec::fec never gets it from here (its
# GEMM picks its kernel at run time either way).
if(FEC_NATIVE_ARCH AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  # -ffp-contract=off: with FMA available GCC would otherwise fuse a * b + c in C++ wherever it
  # likes, so the same expression could round differently in two places (the test
  # Kernels.ZipAndBroadcastToAgainstIndexLoops caught it); explicit FMAs (the GEMM kernels,
  # Eigen's packets) are kept.
  add_compile_options(-march=native -ffp-contract=off)
  # GCC 12 reports Eigen's AVX-512 transposes (its own headers' `__m512 __Y = __Y;`) as
  # maybe-uninitialized once inlined; the dev preset (no -march) keeps the warning as an error.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    add_compile_options(-Wno-maybe-uninitialized)
  endif()
endif()
