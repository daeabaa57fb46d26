# One test executable per folder under tests/ (tests/core -> fec_core_tests), built from
# every *_test.cpp in it, so adding a test file needs no CMake edit. tests/support holds
# shared helpers (gradient checker, fixture loader) and is not a test folder.
find_package(GTest REQUIRED)
include(GoogleTest)

add_library(fec_test_support INTERFACE)
target_include_directories(fec_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(fec_test_support INTERFACE
  FEC_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
target_link_libraries(fec_test_support INTERFACE fec::fec GTest::gtest GTest::gtest_main)

# One precompiled header for every per-folder test program: gtest, Eigen, nlohmann_json and the
# core parse once instead of once per test file (most of a test file's compile time).
add_library(fec_test_pch OBJECT ${CMAKE_CURRENT_SOURCE_DIR}/support/pch.cpp)
target_link_libraries(fec_test_pch PRIVATE fec_test_support)
target_precompile_headers(fec_test_pch PRIVATE <gtest/gtest.h> <Eigen/Core> <nlohmann/json.hpp>
                          <fec/core.hpp>)

# fec_test_setup(<exe>): what every test program gets: the shared precompiled header, and a
# unity build — a folder's test files compile as one translation unit, so the templates they
# share (the same layers in float and double) are instantiated once per folder instead of once
# per file. Each file keeps its helpers in `namespace FEC_TEST_UNIT`, a name unique per file.
function(fec_test_setup exe)
  target_precompile_headers(${exe} REUSE_FROM fec_test_pch)
  set_target_properties(${exe} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0
                        UNITY_BUILD_UNIQUE_ID FEC_TEST_UNIT)
endfunction()

file(GLOB fec_test_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}
     ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir IN LISTS fec_test_dirs)
  # fuzz/ holds the libFuzzer targets (FEC_BUILD_FUZZERS, added from the top level).
  if(NOT IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${dir} OR dir STREQUAL "support" OR dir STREQUAL "data"
     OR dir STREQUAL "fuzz")
    continue()
  endif()
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})   # a folder with needs of its own (extra libraries, labels)
    continue()
  endif()
  file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cpp)
  if(NOT srcs)
    continue()
  endif()
  set(exe fec_${dir}_tests)
  add_executable(${exe} ${srcs})
  target_link_libraries(${exe} PRIVATE fec_test_support)
  fec_test_setup(${exe})
  gtest_discover_tests(${exe} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${dir})
endforeach()
