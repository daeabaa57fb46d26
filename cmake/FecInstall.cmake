# Install rules for the header-only package: the headers, the exported target fec::fec
# (fecTargets.cmake), fecConfig.cmake + fecConfigVersion.cmake for find_package(fec CONFIG),
# and share/pkgconfig/fec.pc for build systems that are not CMake.
#
# Everything is architecture independent (headers only), so the CMake files go to
# share/cmake/fec and the pkg-config file to share/pkgconfig, as Eigen does.
include(CMakePackageConfigHelpers)

set(FEC_INSTALL_CMAKEDIR "${CMAKE_INSTALL_DATADIR}/cmake/fec"
    CACHE STRING "Where fecConfig.cmake is installed, relative to the prefix")
set(FEC_INSTALL_PKGCONFIGDIR "${CMAKE_INSTALL_DATADIR}/pkgconfig"
    CACHE STRING "Where fec.pc is installed, relative to the prefix")
mark_as_advanced(FEC_INSTALL_CMAKEDIR FEC_INSTALL_PKGCONFIGDIR)

install(DIRECTORY "${PROJECT_SOURCE_DIR}/include/fec"
        DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}"
        FILES_MATCHING PATTERN "*.hpp" PATTERN "*.h" PATTERN "*.inl")

set_target_properties(fec PROPERTIES EXPORT_NAME fec)
install(TARGETS fec EXPORT fecTargets)
install(EXPORT fecTargets
        NAMESPACE fec::
        FILE fecTargets.cmake
        DESTINATION "${FEC_INSTALL_CMAKEDIR}")

# What the installed config must look up again: exactly what this build linked.
get_target_property(_fec_links fec INTERFACE_LINK_LIBRARIES)
set(FEC_CONFIG_USES_OPENMP OFF)
if("OpenMP::OpenMP_CXX" IN_LIST _fec_links)
  set(FEC_CONFIG_USES_OPENMP ON)
endif()
set(FEC_CONFIG_USES_BLAS OFF)
if(FEC_USE_BLAS AND BLAS_FOUND)
  set(FEC_CONFIG_USES_BLAS ON)
endif()
unset(_fec_links)

configure_package_config_file(
  "${PROJECT_SOURCE_DIR}/cmake/fecConfig.cmake.in"
  "${PROJECT_BINARY_DIR}/fecConfig.cmake"
  INSTALL_DESTINATION "${FEC_INSTALL_CMAKEDIR}"
  PATH_VARS CMAKE_INSTALL_INCLUDEDIR)
write_basic_package_version_file(
  "${PROJECT_BINARY_DIR}/fecConfigVersion.cmake"
  VERSION "${PROJECT_VERSION}"
  COMPATIBILITY SameMajorVersion
  ARCH_INDEPENDENT)
install(FILES "${PROJECT_BINARY_DIR}/fecConfig.cmake" "${PROJECT_BINARY_DIR}/fecConfigVersion.cmake"
        DESTINATION "${FEC_INSTALL_CMAKEDIR}")

# pkg-config: header-only, so only Cflags (and OpenMP's flag when this build used it).
# The prefix is computed from the .pc file's own place, so the install is relocatable.
file(RELATIVE_PATH FEC_PC_PREFIX_FROM_PCFILEDIR
     "${CMAKE_INSTALL_PREFIX}/${FEC_INSTALL_PKGCONFIGDIR}" "${CMAKE_INSTALL_PREFIX}")
string(REGEX REPLACE "/$" "" FEC_PC_PREFIX_FROM_PCFILEDIR "${FEC_PC_PREFIX_FROM_PCFILEDIR}")
set(FEC_PC_EXTRA_CFLAGS "")
set(FEC_PC_LIBS "")
if(FEC_CONFIG_USES_OPENMP)
  string(APPEND FEC_PC_EXTRA_CFLAGS " ${OpenMP_CXX_FLAGS} -DFEC_HAS_OPENMP=1")
  set(FEC_PC_LIBS "${OpenMP_CXX_FLAGS}")
endif()
if(FEC_CONFIG_USES_BLAS)
  string(APPEND FEC_PC_EXTRA_CFLAGS " -DEIGEN_USE_BLAS")
  foreach(_lib IN LISTS BLAS_LIBRARIES)
    string(APPEND FEC_PC_LIBS " ${_lib}")
  endforeach()
  unset(_lib)
endif()
configure_file("${PROJECT_SOURCE_DIR}/cmake/fec.pc.in" "${PROJECT_BINARY_DIR}/fec.pc" @ONLY)
install(FILES "${PROJECT_BINARY_DIR}/fec.pc" DESTINATION "${FEC_INSTALL_PKGCONFIGDIR}")
