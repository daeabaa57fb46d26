# A tiny project that uses fec the way a user's project would. FEC_CONSUME picks how:
#   install       find_package(fec <FEC_REQUIRED_VERSION> CONFIG REQUIRED) (CMAKE_PREFIX_PATH)
#   subdirectory  add_subdirectory(<FEC_SOURCE_DIR>)
#   fetchcontent  FetchContent from FEC_ARCHIVE (a URL or a local archive)
# It is driven by ../consume.cmake; by hand, e.g.
#   cmake -S . -B /tmp/c -DFEC_CONSUME=install -DCMAKE_PREFIX_PATH=/usr/local
cmake_minimum_required(VERSION 3.20)
project(fec_consumer LANGUAGES CXX)

set(FEC_CONSUME "install" CACHE STRING "How to take fec: install, subdirectory or fetchcontent")
set(FEC_REQUIRED_VERSION "0.1" CACHE STRING "The version asked of find_package(fec)")
option(FEC_CONSUMER_WERROR "Fail on any warning, fec's headers included" ON)

if(FEC_CONSUME STREQUAL "install")
  find_package(fec ${FEC_REQUIRED_VERSION} CONFIG REQUIRED)
  message(STATUS "fec ${fec_VERSION} from ${fec_DIR}")
  if(FEC_EXPECTED_PREFIX)
    string(FIND "${fec_DIR}" "${FEC_EXPECTED_PREFIX}/" at)
    if(NOT at EQUAL 0)
      message(FATAL_ERROR "found fec in ${fec_DIR}, expected it under ${FEC_EXPECTED_PREFIX}")
    endif()
  endif()
elseif(FEC_CONSUME STREQUAL "subdirectory")
  add_subdirectory("${FEC_SOURCE_DIR}" fec)
elseif(FEC_CONSUME STREQUAL "fetchcontent")
  include(FetchContent)
  FetchContent_Declare(fec URL "${FEC_ARCHIVE}" DOWNLOAD_EXTRACT_TIMESTAMP TRUE)
  FetchContent_MakeAvailable(fec)
else()
  message(FATAL_ERROR "FEC_CONSUME must be install, subdirectory or fetchcontent, got '${FEC_CONSUME}'")
endif()

if(NOT TARGET fec::fec)
  message(FATAL_ERROR "fec::fec is not defined after taking fec by '${FEC_CONSUME}'")
endif()
# As a sub-project fec must stay quiet: no tests, examples or install rules of its own.
if(TARGET fec_test_support)
  message(FATAL_ERROR "fec built its test suite inside a consumer project")
endif()
# fec::fec carries requirements (include path, C++20, dependencies), never flags.
get_target_property(fec_opts fec::fec INTERFACE_COMPILE_OPTIONS)
if(fec_opts)
  message(FATAL_ERROR "fec::fec forces compile options on its consumers: ${fec_opts}")
endif()

add_executable(fec_consumer main.cpp)
target_link_libraries(fec_consumer PRIVATE fec::fec)   # no CMAKE_CXX_STANDARD: C++20 comes from fec
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(fec_consumer PRIVATE -Wall -Wextra -Wpedantic
                         $<$<BOOL:${FEC_CONSUMER_WERROR}>:-Werror>)
endif()
