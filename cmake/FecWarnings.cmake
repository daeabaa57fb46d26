# Warning flags for fec's own programs (tests, examples, benchmarks).
#
# They are set as directory options of the fec source tree, so they reach only the targets
# defined below it; the fec::fec INTERFACE target carries no flags, and a project that
# consumes fec (installed, add_subdirectory or FetchContent) keeps its own.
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
