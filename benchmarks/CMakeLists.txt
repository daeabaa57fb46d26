# Google Benchmark programs; libtorch is the side-by-side anchor where installed.
find_package(benchmark REQUIRED)
