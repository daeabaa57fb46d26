# The analytic kitchen: a header-only INTERFACE target (include <kitchen/env.hpp>) and its
# programs. PNG output uses Debian's libstb-dev (header only, <stb/stb_image_write.h>), the
# programs' flags CLI11.
add_library(fec_kitchen INTERFACE)
add_library(fec::kitchen ALIAS fec_kitchen)
target_include_directories(fec_kitchen INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fec_kitchen INTERFACE fec::fec)

find_package(CLI11 CONFIG QUIET)
foreach(prog kitchen_strips kitchen_record kitchen_bc kitchen_bcrl)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${prog}.cpp)
    add_executable(${prog} ${prog}.cpp)
    target_link_libraries(${prog} PRIVATE fec_kitchen)
    if(TARGET CLI11::CLI11)
      target_link_libraries(${prog} PRIVATE CLI11::CLI11)
    endif()
  endif()
endforeach()
