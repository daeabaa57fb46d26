# Task grounding programs: fec-ground (commands on stdin -> JSON task specs) and
# grounding_rollout (spec + robot-free rollout PNG strip for each kitchen task). Both use the
# kitchen (examples/kitchen: seeds, renderer) and CLI11; fec-ground gets the HTTP reasoner
# when libcurl is found and FEC_WITH_CURL is on.
find_package(CLI11 CONFIG QUIET)
set(fec_grounding_kitchen_ontology "${PROJECT_SOURCE_DIR}/examples/kitchen/ontology.json")

foreach(prog fec-ground grounding_rollout)
  string(REPLACE "-" "_" src ${prog})
  add_executable(${prog} ${src}.cpp)
  target_link_libraries(${prog} PRIVATE fec_kitchen)
  target_compile_definitions(${prog} PRIVATE FEC_KITCHEN_ONTOLOGY="${fec_grounding_kitchen_ontology}")
  if(TARGET CLI11::CLI11)
    target_link_libraries(${prog} PRIVATE CLI11::CLI11)
  endif()
endforeach()

if(FEC_WITH_CURL)
  find_package(CURL)
  if(CURL_FOUND)
    target_link_libraries(fec-ground PRIVATE CURL::libcurl)
    target_compile_definitions(fec-ground PRIVATE FEC_HAS_CURL=1)
  endif()
endif()
