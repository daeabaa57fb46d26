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

# FEC_NATIVE_ARCH: compile fec's own programs for this machine's CPU (AVX2/FMA/AVX-512),
# as libtorch's kernels are (it dispatches at run time). The bench preset turns it on so
# the side-by-side ratios compare like with like; tests stay generic.
if(FEC_NATIVE_ARCH AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  add_compile_options(-march=native)
endif()
