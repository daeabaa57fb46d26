# Finds what the fec::fec target needs. Kept in one place so the installed package
# config can repeat the same lookups (see fecConfig.cmake.in).
include(GNUInstallDirs)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
if(FEC_USE_OPENMP)
  find_package(OpenMP COMPONENTS CXX)
endif()
if(FEC_USE_BLAS)
  find_package(BLAS)
endif()
