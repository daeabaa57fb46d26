cmake_minimum_required(VERSION 3.20)
project(fec VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Future-Experience Conditioning for robot policies: a header-only C++20 toolkit")

# fec is header-only: the target carries include paths, the C++20 requirement and the
# dependencies. Everything else here (tests, examples, benchmarks) is optional.
set(FEC_IS_TOP_LEVEL OFF)
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(FEC_IS_TOP_LEVEL ON)
endif()

option(FEC_BUILD_TESTS "Build the GoogleTest suite" ${FEC_IS_TOP_LEVEL})
option(FEC_BUILD_EXAMPLES "Build the example programs (kitchen, quickstart, ...)" ${FEC_IS_TOP_LEVEL})
option(FEC_BUILD_BENCHMARKS "Build the Google Benchmark programs" OFF)
option(FEC_BUILD_FUZZERS "Build the libFuzzer targets of tests/fuzz (clang; the fuzz preset)" OFF)
option(FEC_USE_OPENMP "Parallelise kernels with OpenMP" ON)
option(FEC_USE_BLAS "Let Eigen call an external BLAS (EIGEN_USE_BLAS)" OFF)
option(FEC_WITH_CURL "Build the HTTP reasoner on libcurl" ON)
option(FEC_INSTALL "Generate the install rules" ${FEC_IS_TOP_LEVEL})
option(FEC_NATIVE_ARCH "Compile fec's own programs with -march=native" OFF)
option(FEC_WARNINGS_AS_ERRORS "Treat warnings in fec's own tests, examples and benchmarks as errors" OFF)

if(FEC_IS_TOP_LEVEL AND NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
include(FecDependencies)
include(FecWarnings)   # fec's own targets only; fec::fec forces no flags on consumers

add_library(fec INTERFACE)
add_library(fec::fec ALIAS fec)
target_compile_features(fec INTERFACE cxx_std_20)
target_include_directories(fec INTERFACE
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(fec INTERFACE Eigen3::Eigen nlohmann_json::nlohmann_json)
if(FEC_USE_OPENMP AND OpenMP_CXX_FOUND)
  target_link_libraries(fec INTERFACE OpenMP::OpenMP_CXX)
  target_compile_definitions(fec INTERFACE FEC_HAS_OPENMP=1)
endif()
if(FEC_USE_BLAS AND BLAS_FOUND)
  target_link_libraries(fec INTERFACE ${BLAS_LIBRARIES})
  target_compile_definitions(fec INTERFACE EIGEN_USE_BLAS)
endif()

if(FEC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(FEC_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(FEC_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(FEC_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
if(FEC_INSTALL)
  include(FecInstall)
endif()
