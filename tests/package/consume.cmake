# Driver of one package test (see CMakeLists.txt here); run as
#   cmake -DMODE=<install|version_mismatch|pkgconfig|subdirectory|fetchcontent|openmp_by_hand>
#         -DFEC_SOURCE_DIR=... -DFEC_BINARY_DIR=... -DCONSUMER_DIR=... -DWORK_DIR=...
#         -DGENERATOR=... [-DMAKE_PROGRAM=...] [-DCXX_COMPILER=...] [-DPKG_CONFIG=...]
#         [-DOPENMP_FLAGS=...]
#         -P consume.cmake
# Each mode starts from an empty WORK_DIR, and every step's failure stops it with the
# step's own output.
cmake_minimum_required(VERSION 3.20)

foreach(var MODE FEC_SOURCE_DIR FEC_BINARY_DIR CONSUMER_DIR WORK_DIR GENERATOR)
  if(NOT DEFINED ${var} OR "${${var}}" STREQUAL "")
    message(FATAL_ERROR "consume.cmake: -D${var}=... is required")
  endif()
endforeach()

set(prefix "${WORK_DIR}/prefix")
set(build "${WORK_DIR}/build")
set(expected_output "fec consumer: ok")
file(REMOVE_RECURSE "${WORK_DIR}")
file(MAKE_DIRECTORY "${WORK_DIR}")

# run(<what> <command...>): runs the command, stops the test when it fails; its output
# is left in `run_output`.
function(run what)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(NOT rc EQUAL 0)
    string(REPLACE ";" " " cmd "${ARGN}")
    message(FATAL_ERROR "${what} failed (exit ${rc}): ${cmd}\n${out}")
  endif()
  set(run_output "${out}" PARENT_SCOPE)
endfunction()

function(install_fec)
  run("cmake --install" "${CMAKE_COMMAND}" --install "${FEC_BINARY_DIR}" --prefix "${prefix}")
  foreach(f include/fec/fec.hpp include/fec/core/error.hpp
            share/cmake/fec/fecConfig.cmake share/cmake/fec/fecConfigVersion.cmake
            share/cmake/fec/fecTargets.cmake share/pkgconfig/fec.pc)
    if(NOT EXISTS "${prefix}/${f}")
      message(FATAL_ERROR "install: ${prefix}/${f} is missing")
    endif()
  endforeach()
endfunction()

set(configure_args -S "${CONSUMER_DIR}" -B "${build}" -G "${GENERATOR}")
if(MAKE_PROGRAM)
  list(APPEND configure_args "-DCMAKE_MAKE_PROGRAM=${MAKE_PROGRAM}")
endif()
if(CXX_COMPILER)
  list(APPEND configure_args "-DCMAKE_CXX_COMPILER=${CXX_COMPILER}")
endif()

# Configures, builds and runs the consumer with the extra cache entries given.
function(build_and_run_consumer)
  run("configure the consumer" "${CMAKE_COMMAND}" ${configure_args} ${ARGN})
  run("build the consumer" "${CMAKE_COMMAND}" --build "${build}")
  run("run the consumer" "${build}/fec_consumer")
  check_output("${run_output}")
endfunction()

function(check_output out)
  if(NOT out MATCHES "${expected_output}")
    message(FATAL_ERROR "the consumer ran but did not print '${expected_output}':\n${out}")
  endif()
  message(STATUS "consumer output:\n${out}")
endfunction()

if(MODE STREQUAL "install")
  install_fec()
  build_and_run_consumer(-DFEC_CONSUME=install "-DCMAKE_PREFIX_PATH=${prefix}"
                         "-DFEC_EXPECTED_PREFIX=${prefix}")

elseif(MODE STREQUAL "version_mismatch")
  # fec is 0.x; SameMajorVersion must refuse a request for 1.0.
  install_fec()
  execute_process(COMMAND "${CMAKE_COMMAND}" ${configure_args} -DFEC_CONSUME=install
                          -DFEC_REQUIRED_VERSION=1.0 "-DCMAKE_PREFIX_PATH=${prefix}"
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(rc EQUAL 0)
    message(FATAL_ERROR "find_package(fec 1.0) was accepted by a 0.x install:\n${out}")
  endif()
  if(NOT out MATCHES "requested version \"1\\.0\"" OR NOT out MATCHES "version: 0\\.")
    message(FATAL_ERROR "the configure failed, but not on fec's version:\n${out}")
  endif()
  message(STATUS "refused as expected:\n${out}")

elseif(MODE STREQUAL "pkgconfig")
  if(NOT PKG_CONFIG)
    message(FATAL_ERROR "consume.cmake: -DPKG_CONFIG=... is required for MODE=pkgconfig")
  endif()
  install_fec()
  set(pc_env "${CMAKE_COMMAND}" -E env "PKG_CONFIG_PATH=${prefix}/share/pkgconfig")
  run("pkg-config --modversion fec" ${pc_env} "${PKG_CONFIG}" --modversion fec)
  file(STRINGS "${FEC_SOURCE_DIR}/CMakeLists.txt" project_line REGEX "project\\(fec VERSION")
  string(REGEX MATCH "VERSION ([0-9.]+)" _ "${project_line}")
  string(STRIP "${run_output}" pc_version)
  if(NOT pc_version STREQUAL CMAKE_MATCH_1)
    message(FATAL_ERROR "pkg-config reports fec ${pc_version}, the project is ${CMAKE_MATCH_1}")
  endif()
  run("pkg-config --cflags --libs fec" ${pc_env} "${PKG_CONFIG}" --cflags --libs fec)
  string(STRIP "${run_output}" pc_flags)
  string(FIND "${pc_flags}" "-I${prefix}/" at)
  if(at EQUAL -1)
    message(FATAL_ERROR "pkg-config's include path does not point into ${prefix}: ${pc_flags}")
  endif()
  separate_arguments(pc_flags UNIX_COMMAND "${pc_flags}")
  if(NOT CXX_COMPILER)
    set(CXX_COMPILER c++)
  endif()
  run("compile with pkg-config's flags" "${CXX_COMPILER}" "${CONSUMER_DIR}/main.cpp"
      ${pc_flags} -o "${WORK_DIR}/fec_consumer")
  run("run the consumer" "${WORK_DIR}/fec_consumer")
  check_output("${run_output}")

elseif(MODE STREQUAL "subdirectory")
  build_and_run_consumer(-DFEC_CONSUME=subdirectory "-DFEC_SOURCE_DIR=${FEC_SOURCE_DIR}")

elseif(MODE STREQUAL "fetchcontent")
  # An archive of the working tree as it is (build folders and .git left out), so the test
  # sees uncommitted edits too and needs neither git nor a network.
  file(GLOB entries RELATIVE "${FEC_SOURCE_DIR}" "${FEC_SOURCE_DIR}/*")
  list(FILTER entries EXCLUDE REGEX "^(\\.git|build.*|out)$")
  set(archive "${WORK_DIR}/fec-src.tar.gz")
  execute_process(COMMAND "${CMAKE_COMMAND}" -E tar czf "${archive}" -- ${entries}
                  WORKING_DIRECTORY "${FEC_SOURCE_DIR}" RESULT_VARIABLE rc ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "could not archive ${FEC_SOURCE_DIR}: ${err}")
  endif()
  build_and_run_consumer(-DFEC_CONSUME=fetchcontent "-DFEC_ARCHIVE=${archive}")

elseif(MODE STREQUAL "openmp_by_hand")
  # The way a user compiles without CMake or pkg-config: the include path and the compiler's
  # OpenMP flag, nothing else. fec must derive FEC_HAS_OPENMP from _OPENMP.
  if(NOT OPENMP_FLAGS)
    message(FATAL_ERROR "consume.cmake: -DOPENMP_FLAGS=... is required for MODE=openmp_by_hand")
  endif()
  if(NOT CXX_COMPILER)
    set(CXX_COMPILER c++)
  endif()
  separate_arguments(omp_flags UNIX_COMMAND "${OPENMP_FLAGS}")
  run("compile with ${OPENMP_FLAGS} only" "${CXX_COMPILER}" -std=c++20 -Wall -Wextra -Werror ${omp_flags}
      "-I${FEC_SOURCE_DIR}/include" "${CONSUMER_DIR}/openmp_by_hand.cpp" -o "${WORK_DIR}/fec_openmp")
  run("run with OMP_NUM_THREADS=2" "${CMAKE_COMMAND}" -E env OMP_NUM_THREADS=2 "${WORK_DIR}/fec_openmp")
  if(NOT run_output MATCHES "fec openmp: ok")
    message(FATAL_ERROR "fec did not run on two threads:\n${run_output}")
  endif()
  message(STATUS "${run_output}")

else()
  message(FATAL_ERROR "consume.cmake: unknown MODE '${MODE}'")
endif()
