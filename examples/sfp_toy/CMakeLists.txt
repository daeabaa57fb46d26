# The SFP 2-D toy (issue 11): a header (sfp_toy.hpp) shared with tests/policy, and the program
# that draws it (sfp_toy; PNG output through Debian's libstb-dev, header only,
# <stb/stb_image_write.h>).
find_package(CLI11 CONFIG REQUIRED)
add_executable(sfp_toy sfp_toy.cpp)
target_include_directories(sfp_toy PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sfp_toy PRIVATE fec::fec CLI11::CLI11)
