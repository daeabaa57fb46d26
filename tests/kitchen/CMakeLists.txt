# fec_kitchen_tests: the analytic kitchen (examples/kitchen). Defined here rather than by the
# generic per-folder rule because it needs the kitchen's include directory; that directory is
# added directly so the tests build even when FEC_BUILD_EXAMPLES is off.
file(GLOB kitchen_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
list(FILTER kitchen_test_srcs EXCLUDE REGEX "/env_alloc_test\\.cpp$|_long_test\\.cpp$")
add_executable(fec_kitchen_tests ${kitchen_test_srcs})
target_include_directories(fec_kitchen_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/kitchen)
target_link_libraries(fec_kitchen_tests PRIVATE fec_test_support)
fec_test_setup(fec_kitchen_tests)
# It defines STB_IMAGE_WRITE_IMPLEMENTATION before including stb: it must stay its own unit.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/renderer_test.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
gtest_discover_tests(fec_kitchen_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS kitchen)

# fec_kitchen_alloc_tests: env_alloc_test.cpp replaces the global operator new/delete with
# counters, so it is a program of its own and one translation unit (no unity build, no shared
# precompiled header): the count covers exactly the calls it measures.
add_executable(fec_kitchen_alloc_tests ${CMAKE_CURRENT_SOURCE_DIR}/env_alloc_test.cpp)
target_include_directories(fec_kitchen_alloc_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/kitchen)
target_link_libraries(fec_kitchen_alloc_tests PRIVATE fec_test_support)
gtest_discover_tests(fec_kitchen_alloc_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS kitchen)

# fec_kitchen_long_tests (label long, out of the default run): the BC check of kitchen_bc,
# minutes of recording, training and closed-loop evaluation.
add_executable(fec_kitchen_long_tests ${CMAKE_CURRENT_SOURCE_DIR}/bc_long_test.cpp)
target_include_directories(fec_kitchen_long_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/kitchen)
target_link_libraries(fec_kitchen_long_tests PRIVATE fec_test_support)
gtest_discover_tests(fec_kitchen_long_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS long TIMEOUT 3600)
