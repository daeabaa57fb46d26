# fec_experiment_tests: the experiment's protocol, records, tables and report
# (examples/experiment/experiment). Its own rule for the include directory, as the kitchen's.
file(GLOB experiment_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
add_executable(fec_experiment_tests ${experiment_test_srcs})
target_include_directories(fec_experiment_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/experiment)
target_link_libraries(fec_experiment_tests PRIVATE fec_test_support)
fec_test_setup(fec_experiment_tests)
gtest_discover_tests(fec_experiment_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS experiment)
