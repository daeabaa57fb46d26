# fec-experiment: the paper's study end to end on the analytic kitchen (issue 14). Its headers
# (experiment/: protocol, records and tables, report) are an INTERFACE target the tests use too.
find_package(CLI11 CONFIG REQUIRED)
add_library(fec_experiment_lib INTERFACE)
target_include_directories(fec_experiment_lib INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fec_experiment_lib INTERFACE fec::fec)

add_executable(fec-experiment fec_experiment.cpp)
target_include_directories(fec-experiment PRIVATE ${PROJECT_SOURCE_DIR}/examples/diffusion)
target_link_libraries(fec-experiment PRIVATE fec_experiment_lib fec_kitchen CLI11::CLI11)
target_compile_definitions(fec-experiment PRIVATE
  FEC_KITCHEN_ONTOLOGY="${PROJECT_SOURCE_DIR}/examples/kitchen/ontology.json")

if(FEC_WITH_CURL)
  find_package(CURL)
  if(CURL_FOUND)  # --reasoner http (an OpenAI-compatible server) as well as the embedded rule reasoner
    target_link_libraries(fec-experiment PRIVATE CURL::libcurl)
    target_compile_definitions(fec-experiment PRIVATE FEC_HAS_CURL=1)
  endif()
endif()

if(FEC_BUILD_TESTS)
  # A tiny run of every phase (two tasks, toy budgets), then its index.html in headless Chromium
  # (skipped where Chromium is not installed; cmake/fec.sh test installs it).
  set(fec_experiment_tiny ${CMAKE_CURRENT_BINARY_DIR}/tiny_run)
  add_test(NAME experiment.tiny_run
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tiny_run_test.sh $<TARGET_FILE:fec-experiment> ${fec_experiment_tiny})
  set_tests_properties(experiment.tiny_run PROPERTIES LABELS "experiment;examples" ENVIRONMENT OMP_NUM_THREADS=1
                       TIMEOUT 900 FIXTURES_SETUP fec_experiment_results)
  add_test(NAME experiment.html_dom COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/html_dom_test.sh ${fec_experiment_tiny})
  set_tests_properties(experiment.html_dom PROPERTIES LABELS "experiment;examples" TIMEOUT 120
                       FIXTURES_REQUIRED fec_experiment_results SKIP_RETURN_CODE 77)
endif()
