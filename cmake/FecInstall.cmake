# Install rules: headers, exported target, package config + version, pkg-config file.
# (Filled in by the packaging work; kept minimal until then.)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/include/fec DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
