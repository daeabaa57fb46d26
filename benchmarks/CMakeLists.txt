# Google Benchmark programs. Each folder mirrors include/fec; every *_bench.cpp in a folder
# goes into one program fec_<folder>_bench. libtorch (Debian libtorch-dev) is the side-by-side
# anchor: when it is found, FEC_BENCH_HAVE_TORCH is defined and each program also times the
# same computation in libtorch and prints fec/torch time ratios (benchmarks/support/bench_main.hpp).
find_package(benchmark REQUIRED)
find_package(Torch QUIET)
if(Torch_FOUND)
  message(STATUS "fec benchmarks: libtorch ${Torch_VERSION} found, timing it side by side")
else()
  message(STATUS "fec benchmarks: libtorch not found, fec-only timings")
endif()

# The compiler and flags fec's side is built with, for each program's header (support/machine.hpp).
string(TOUPPER "${CMAKE_BUILD_TYPE}" fec_bench_config)
get_directory_property(fec_bench_options COMPILE_OPTIONS)
list(JOIN fec_bench_options " " fec_bench_options)
string(STRIP "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}, ${CMAKE_BUILD_TYPE}: ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${fec_bench_config}} ${fec_bench_options}" fec_bench_flags)

add_library(fec_bench_support INTERFACE)
target_compile_definitions(fec_bench_support INTERFACE "FEC_BENCH_BUILD_FLAGS=\"${fec_bench_flags}\"")
target_include_directories(fec_bench_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fec_bench_support INTERFACE fec::fec benchmark::benchmark)
if(Torch_FOUND)
  target_link_libraries(fec_bench_support INTERFACE ${TORCH_LIBRARIES})
  target_compile_definitions(fec_bench_support INTERFACE FEC_BENCH_HAVE_TORCH=1)
endif()

file(GLOB fec_bench_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir IN LISTS fec_bench_dirs)
  if(NOT IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${dir} OR dir STREQUAL "support")
    continue()
  endif()
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})  # a folder with needs of its own (the kitchen)
    continue()
  endif()
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_bench.cpp)
  if(srcs)
    add_executable(fec_${dir}_bench ${srcs})
    target_link_libraries(fec_${dir}_bench PRIVATE fec_bench_support)
  endif()
endforeach()
