# Pendulum-v1 (gymnasium's dynamics) and TD3 on it: a header-only target (pendulum.hpp,
# pendulum_td3.hpp) shared by the program and tests/rl.
add_library(fec_pendulum INTERFACE)
target_include_directories(fec_pendulum INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fec_pendulum INTERFACE fec::fec)

find_package(CLI11 CONFIG REQUIRED)
add_executable(fec_pendulum_td3 pendulum_td3.cpp)
target_link_libraries(fec_pendulum_td3 PRIVATE fec_pendulum CLI11::CLI11)
