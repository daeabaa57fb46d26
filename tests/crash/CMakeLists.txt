# fec_crash_tests: SIGKILL at random moments (mid-write included) of small TD3 and diffusion
# trainings, then bitwise resume (kill_resume_test.cpp). fec_crash_worker is the program
# they kill; both include examples/pendulum and the diffusion tests' tiny U-Net.
add_executable(fec_crash_worker ${CMAKE_CURRENT_SOURCE_DIR}/crash_worker.cpp)
target_include_directories(fec_crash_worker PRIVATE ${PROJECT_SOURCE_DIR}/examples/pendulum)
target_include_directories(fec_crash_worker PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(fec_crash_worker PRIVATE fec::fec)

add_executable(fec_crash_tests ${CMAKE_CURRENT_SOURCE_DIR}/kill_resume_test.cpp)
target_include_directories(fec_crash_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/pendulum)
target_compile_definitions(fec_crash_tests PRIVATE FEC_CRASH_WORKER="$<TARGET_FILE:fec_crash_worker>"
                           FEC_CRASH_SCRATCH="${CMAKE_CURRENT_BINARY_DIR}")
target_link_libraries(fec_crash_tests PRIVATE fec_test_support)
add_dependencies(fec_crash_tests fec_crash_worker)
fec_test_setup(fec_crash_tests)
gtest_discover_tests(fec_crash_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS crash)
