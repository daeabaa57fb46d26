# fec_policy_tests: fec::policy (the residual actor and critics of BC+RL, their TD3 update) and
# the fine-tuning reward of fec::rl (fec/rl/reward.hpp), label policy. The 2-D flow toy's
# header (examples/sfp_toy) is on the include path directly, so the tests build even when
# FEC_BUILD_EXAMPLES is off.
file(GLOB policy_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
add_executable(fec_policy_tests ${policy_test_srcs})
target_include_directories(fec_policy_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/sfp_toy)
target_link_libraries(fec_policy_tests PRIVATE fec_test_support)
fec_test_setup(fec_policy_tests)
gtest_discover_tests(fec_policy_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS policy)

# The sfp_toy program end to end at a small size; it is built with the examples, so the test
# exists only with them. One OpenMP thread: at these sizes thread hand-offs cost more than they
# save (0.4 s instead of 5 s measured on a loaded 2-core machine).
if(FEC_BUILD_EXAMPLES)
  add_test(NAME sfp_toy_smoke COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/sfp_toy_smoke_test.sh $<TARGET_FILE:sfp_toy>)
  set_tests_properties(sfp_toy_smoke PROPERTIES LABELS policy TIMEOUT 120
                      ENVIRONMENT OMP_NUM_THREADS=1)
endif()
