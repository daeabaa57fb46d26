# fec_kitchen_bench: speed of the analytic kitchen (examples/kitchen) on one core:
# BM_Kitchen_Step (control steps without rendering) and BM_Kitchen_Render64 (64x64 frames).
# Included by benchmarks/CMakeLists.txt with benchmark::benchmark already found; the kitchen's
# include directory is added directly so this builds whether or not the examples are built.
add_executable(fec_kitchen_bench kitchen_bench.cpp)
target_include_directories(fec_kitchen_bench PRIVATE ${PROJECT_SOURCE_DIR}/examples/kitchen)
target_link_libraries(fec_kitchen_bench PRIVATE fec::fec benchmark::benchmark)
