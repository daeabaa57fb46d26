# Package tests (label `package`): a tiny consumer project (consumer/) is configured, built
# and run against fec in each of the ways a user can take it, by the driver consume.cmake:
#   package.install           cmake --install into a temporary prefix, find_package(fec 0.1 CONFIG)
#   package.version_mismatch  the same prefix, find_package(fec 1.0 CONFIG) must be refused
#   package.pkgconfig         the same prefix, `pkg-config --cflags --libs fec` and plain c++
#   package.subdirectory      add_subdirectory(<fec source tree>)
#   package.fetchcontent      FetchContent from an archive of the working tree (no network)
#   package.openmp_by_hand    consumer/openmp_by_hand.cpp compiled by hand with only the
#                             compiler's OpenMP flag (no -DFEC_HAS_OPENMP), run with
#                             OMP_NUM_THREADS=2: fec must use two threads
set(fec_package_common
  "-DFEC_SOURCE_DIR=${fec_SOURCE_DIR}"
  "-DFEC_BINARY_DIR=${fec_BINARY_DIR}"
  "-DCONSUMER_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer"
  "-DGENERATOR=${CMAKE_GENERATOR}"
  "-DMAKE_PROGRAM=${CMAKE_MAKE_PROGRAM}"
  "-DCXX_COMPILER=${CMAKE_CXX_COMPILER}")

set(fec_package_modes subdirectory fetchcontent)
if(FEC_INSTALL)
  list(APPEND fec_package_modes install version_mismatch)
  find_program(FEC_PKG_CONFIG_EXECUTABLE NAMES pkg-config pkgconf)
  if(FEC_PKG_CONFIG_EXECUTABLE)
    list(APPEND fec_package_modes pkgconfig)
    list(APPEND fec_package_common "-DPKG_CONFIG=${FEC_PKG_CONFIG_EXECUTABLE}")
  else()
    message(STATUS "fec: pkg-config not found, package.pkgconfig is not registered")
  endif()
else()
  message(STATUS "fec: FEC_INSTALL is OFF, the install-based package tests are not registered")
endif()

if(OpenMP_CXX_FOUND)
  list(APPEND fec_package_modes openmp_by_hand)
  list(APPEND fec_package_common "-DOPENMP_FLAGS=${OpenMP_CXX_FLAGS}")
else()
  message(STATUS "fec: no OpenMP for CXX, package.openmp_by_hand is not registered")
endif()

foreach(mode IN LISTS fec_package_modes)
  add_test(NAME package.${mode}
           COMMAND ${CMAKE_COMMAND} ${fec_package_common} "-DMODE=${mode}"
                   "-DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/${mode}"
                   -P "${CMAKE_CURRENT_SOURCE_DIR}/consume.cmake")
  set_tests_properties(package.${mode} PROPERTIES LABELS package TIMEOUT 900)
endforeach()
