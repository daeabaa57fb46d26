// tests/io/io_throughput.cpp: a stand-alone timing of the safetensors paths (not part of the
// test suite: its name does not end in _test.cpp). Build and run from the repository root:
//   g++ -std=c++20 -O2 -Iinclude tests/io/io_throughput.cpp -o /tmp/io_throughput && /tmp/io_throughput [MiB]
// It writes a file of MiB mebibytes of F32 (default 256) in the system temp directory,
// reads it back, and times the F16 / BF16 conversions. It prints one line per measurement.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <numeric>
#include <vector>

#include "fec/io/safetensors.hpp"

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  using namespace fec::io;
  const std::size_t mib = argc > 1 ? std::strtoul(argv[1], nullptr, 10) : 256;
  const std::size_t n = mib * (1u << 20) / sizeof(float);
  std::vector<float> x(n);
  for (std::size_t i = 0; i < n; ++i) x[i] = static_cast<float>(i % 1000) * 0.001f - 0.5f;
  const auto path = std::filesystem::temp_directory_path() / "fec_io_throughput.safetensors";

  SafetensorsWriter w;
  w.add_view("x", {static_cast<std::int64_t>(n)}, x);
  auto t0 = std::chrono::steady_clock::now();
  w.write(path);
  const double t_write = seconds_since(t0);

  std::vector<float> y(n, 0.0f);  // touched here, so page faults stay out of the timings
  t0 = std::chrono::steady_clock::now();
  const auto f = SafetensorsFile::open(path);
  f.read_into("x", std::span<float>(y));
  const double t_read = seconds_since(t0);
  if (y != x) return std::puts("read back differs"), 1;
  t0 = std::chrono::steady_clock::now();
  f.read_into("x", std::span<float>(y));
  const double t_reread = seconds_since(t0);

  std::vector<Float16> h(n, Float16{1});
  t0 = std::chrono::steady_clock::now();
  convert_elements(Dtype::F32, reinterpret_cast<const std::byte*>(x.data()), Dtype::F16,
                   reinterpret_cast<std::byte*>(h.data()), n, "bench");
  const double t_enc16 = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  convert_elements(Dtype::F16, reinterpret_cast<const std::byte*>(h.data()), Dtype::F32,
                   reinterpret_cast<std::byte*>(y.data()), n, "bench");
  const double t_dec16 = seconds_since(t0);
  std::vector<BFloat16> b(n, BFloat16{1});
  t0 = std::chrono::steady_clock::now();
  convert_elements(Dtype::F32, reinterpret_cast<const std::byte*>(x.data()), Dtype::BF16,
                   reinterpret_cast<std::byte*>(b.data()), n, "bench");
  const double t_encb = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  convert_elements(Dtype::BF16, reinterpret_cast<const std::byte*>(b.data()), Dtype::F32,
                   reinterpret_cast<std::byte*>(y.data()), n, "bench");
  const double t_decb = seconds_since(t0);
  std::filesystem::remove(path);

  const double mb = static_cast<double>(n * sizeof(float)) / 1e6;
  std::printf("F32 file of %.0f MB: write (atomic, fsync) %.3f s = %.0f MB/s\n", mb, t_write, mb / t_write);
  std::printf("F32 open + first read_into: %.3f s = %.0f MB/s\n", t_read, mb / t_read);
  std::printf("F32 second read_into (page cache): %.3f s = %.0f MB/s\n", t_reread, mb / t_reread);
  std::printf("F32 -> F16 encode: %.2f ns/element\n", 1e9 * t_enc16 / static_cast<double>(n));
  std::printf("F16 -> F32 decode: %.2f ns/element\n", 1e9 * t_dec16 / static_cast<double>(n));
  std::printf("F32 -> BF16 encode: %.2f ns/element\n", 1e9 * t_encb / static_cast<double>(n));
  std::printf("BF16 -> F32 decode: %.2f ns/element\n", 1e9 * t_decb / static_cast<double>(n));
  return 0;
}
