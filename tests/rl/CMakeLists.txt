# fec_rl_tests: fec::rl (replay buffer, noise, normalisers, TD3) and the Pendulum example, which
# needs examples/pendulum on the include path (added directly, so the tests build even when
# FEC_BUILD_EXAMPLES is off). fec_rl_long_tests: TD3 learning Pendulum-v1 on 3 seeds (label
# long: minutes; out of the default run).
file(GLOB rl_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
list(FILTER rl_test_srcs EXCLUDE REGEX "_long_test\\.cpp$")
add_executable(fec_rl_tests ${rl_test_srcs})
target_include_directories(fec_rl_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/pendulum)
target_link_libraries(fec_rl_tests PRIVATE fec_test_support)
fec_test_setup(fec_rl_tests)
gtest_discover_tests(fec_rl_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS rl)

add_executable(fec_rl_long_tests ${CMAKE_CURRENT_SOURCE_DIR}/pendulum_td3_long_test.cpp)
target_include_directories(fec_rl_long_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/pendulum)
target_link_libraries(fec_rl_long_tests PRIVATE fec_test_support)
gtest_discover_tests(fec_rl_long_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS long TIMEOUT 3600)
