# fec_bad_input_tests: the rows of docs/bad_input.md that no area's own tests assert, and the
# check that every row of that table names a test asserting its error type and message
# (table_test.cpp). Its own CMakeLists for the include directories of the kitchen and Pendulum
# examples, and what the grounding tests' fixtures (grounding_fixtures.hpp) read.
file(GLOB bad_input_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
add_executable(fec_bad_input_tests ${bad_input_test_srcs})
target_include_directories(fec_bad_input_tests PRIVATE ${PROJECT_SOURCE_DIR}/examples/kitchen
                           ${PROJECT_SOURCE_DIR}/examples/pendulum)
target_compile_definitions(fec_bad_input_tests PRIVATE
  FEC_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  FEC_KITCHEN_ONTOLOGY="${PROJECT_SOURCE_DIR}/examples/kitchen/ontology.json"
  FEC_GROUNDING_TEST_DIR="${PROJECT_SOURCE_DIR}/tests/grounding")  # grounding_fixtures.hpp reads both
target_link_libraries(fec_bad_input_tests PRIVATE fec_test_support)
fec_test_setup(fec_bad_input_tests)
gtest_discover_tests(fec_bad_input_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS bad_input)
