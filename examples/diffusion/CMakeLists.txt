# Programs of the latent video diffusion model (issue 12). They render their data with the
# analytic kitchen (examples/kitchen, target fec_kitchen) and write PNGs with libstb-dev.
find_package(CLI11 CONFIG REQUIRED)
add_executable(fec_train_codec train_codec.cpp)
target_link_libraries(fec_train_codec PRIVATE fec_kitchen CLI11::CLI11)
add_executable(fec_train_vdm train_vdm.cpp)
target_link_libraries(fec_train_vdm PRIVATE fec_kitchen CLI11::CLI11)
