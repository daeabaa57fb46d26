# fec_policy_tests: fec::policy (the residual actor and critics of BC+RL, their TD3 update) and
# the fine-tuning reward of fec::rl (fec/rl/reward.hpp), label policy.
file(GLOB policy_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
add_executable(fec_policy_tests ${policy_test_srcs})
target_link_libraries(fec_policy_tests PRIVATE fec_test_support)
fec_test_setup(fec_policy_tests)
gtest_discover_tests(fec_policy_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS policy)
