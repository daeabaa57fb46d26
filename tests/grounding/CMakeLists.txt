# fec_grounding_tests: the task-grounding suite. It has its own CMakeLists because the HTTP
# reasoner tests need libcurl (optional: FEC_WITH_CURL and a found CURL) and threads for the
# loopback server they start.
file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
set(fec_grounding_curl OFF)
if(FEC_WITH_CURL)
  find_package(CURL)
  if(CURL_FOUND)
    set(fec_grounding_curl ON)
  endif()
endif()
if(NOT fec_grounding_curl)
  list(FILTER srcs EXCLUDE REGEX "http_reasoner_test\\.cpp$")
  message(STATUS "fec_grounding_tests: libcurl not used, HTTP reasoner tests skipped")
endif()

# The kitchen integration test reads the analytic kitchen's headers (examples/kitchen).
set(fec_grounding_kitchen_dir ${PROJECT_SOURCE_DIR}/examples/kitchen)
if(NOT EXISTS ${fec_grounding_kitchen_dir}/kitchen/tasks.hpp)
  list(FILTER srcs EXCLUDE REGEX "(kitchen_integration|neutral_scene)_test\\.cpp$")
endif()

find_package(Threads REQUIRED)
add_executable(fec_grounding_tests ${srcs})
target_link_libraries(fec_grounding_tests PRIVATE fec_test_support Threads::Threads)
target_include_directories(fec_grounding_tests PRIVATE ${fec_grounding_kitchen_dir}
                           ${PROJECT_SOURCE_DIR}/examples/grounding)
target_compile_definitions(fec_grounding_tests PRIVATE
  FEC_GROUNDING_TEST_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
  FEC_KITCHEN_ONTOLOGY="${PROJECT_SOURCE_DIR}/examples/kitchen/ontology.json")
if(fec_grounding_curl)
  target_link_libraries(fec_grounding_tests PRIVATE CURL::libcurl)
  target_compile_definitions(fec_grounding_tests PRIVATE FEC_HAS_CURL=1)
endif()
fec_test_setup(fec_grounding_tests)
gtest_discover_tests(fec_grounding_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS grounding)

# fec-ground's command-line contract (exit codes, line numbers, one stream, bounded echo,
# --explain); the program is built with the examples, so the test exists only with them.
if(FEC_BUILD_EXAMPLES)
  add_test(NAME fec_ground_cli COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/fec_ground_cli_test.sh $<TARGET_FILE:fec-ground>)
  set_tests_properties(fec_ground_cli PROPERTIES LABELS grounding)
endif()
