# libFuzzer targets (FEC_BUILD_FUZZERS; the fuzz preset, clang): each reads what fec loads from
# elsewhere, under AddressSanitizer and UndefinedBehaviorSanitizer, from the seed corpus in
# corpus/<name>/. run_fuzzers.sh runs each for a bounded time (cmake/fec.sh fuzz; .ci/run).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "FEC_BUILD_FUZZERS needs clang (libFuzzer): configure with the fuzz preset")
endif()
set(fec_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
foreach(name safetensors grounding_json experiment_state checkpoint)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE fec::fec)
  target_compile_options(fuzz_${name} PRIVATE ${fec_fuzz_flags})
  target_link_options(fuzz_${name} PRIVATE ${fec_fuzz_flags})
endforeach()
target_include_directories(fuzz_experiment_state PRIVATE ${PROJECT_SOURCE_DIR}/examples/experiment)
# The kitchen dataset index: the kitchen's headers (examples/kitchen) are header-only.
add_executable(fuzz_kitchen_dataset fuzz_kitchen_dataset.cpp)
target_include_directories(fuzz_kitchen_dataset PRIVATE ${PROJECT_SOURCE_DIR}/examples/kitchen)
target_link_libraries(fuzz_kitchen_dataset PRIVATE fec::fec)
target_compile_options(fuzz_kitchen_dataset PRIVATE ${fec_fuzz_flags})
target_link_options(fuzz_kitchen_dataset PRIVATE ${fec_fuzz_flags})
# The HTTP reasoner's response handling (libcurl: the header needs it to compile and link).
find_package(CURL)
if(CURL_FOUND)
  add_executable(fuzz_http_response fuzz_http_response.cpp)
  target_link_libraries(fuzz_http_response PRIVATE fec::fec CURL::libcurl)
  target_compile_definitions(fuzz_http_response PRIVATE FEC_HAS_CURL=1)
  target_compile_options(fuzz_http_response PRIVATE ${fec_fuzz_flags})
  target_link_options(fuzz_http_response PRIVATE ${fec_fuzz_flags})
endif()
