# Frame-encoder examples: encode a kitchen clip into g, and the full-size ResNet-18 parity tool
# that tests/fixtures/compare_resnet18_full.py drives.
find_package(CLI11 CONFIG REQUIRED)
add_executable(fec_encode_clip encode_clip.cpp)
target_link_libraries(fec_encode_clip PRIVATE fec_kitchen CLI11::CLI11)
add_executable(fec_resnet_parity resnet_parity.cpp)
target_link_libraries(fec_resnet_parity PRIVATE fec::fec CLI11::CLI11)
