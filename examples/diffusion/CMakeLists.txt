# Programs of the latent video diffusion model (issue 12). They render their data with the
# analytic kitchen (examples/kitchen, target fec_kitchen) and write PNGs with libstb-dev.
find_package(CLI11 CONFIG REQUIRED)
add_executable(fec_train_codec train_codec.cpp)
target_link_libraries(fec_train_codec PRIVATE fec_kitchen CLI11::CLI11)
add_executable(fec_train_vdm train_vdm.cpp)
target_link_libraries(fec_train_vdm PRIVATE fec_kitchen CLI11::CLI11)
if(FEC_BUILD_TESTS)
  add_test(NAME diffusion.programs_smoke
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/smoke_test.sh $<TARGET_FILE:fec_train_codec> $<TARGET_FILE:fec_train_vdm>)
  set_tests_properties(diffusion.programs_smoke PROPERTIES LABELS "diffusion;examples" ENVIRONMENT OMP_NUM_THREADS=1 TIMEOUT 600)
endif()
