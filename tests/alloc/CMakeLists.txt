# fec_alloc_tests: counts every heap allocation the process makes (malloc and its family,
# which operator new goes through) to assert that inference after warm-up makes none. Not a
# unity build and not sharing the precompiled header, so the counting is exact; skipped
# under sanitizers, which replace malloc themselves.
add_executable(fec_alloc_tests ${CMAKE_CURRENT_SOURCE_DIR}/alloc_test.cpp)
target_link_libraries(fec_alloc_tests PRIVATE fec_test_support)
gtest_discover_tests(fec_alloc_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS alloc)
# Symbol names in FEC_ALLOC_TRACE backtraces.
target_link_options(fec_alloc_tests PRIVATE -rdynamic)
