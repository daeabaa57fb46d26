// The memory-bound steps of a training step that are not GEMMs, fec vs libtorch, at the models'
// shapes; the kernels fec splits across threads (kernels/layout.hpp, kernels/elementwise.hpp's
// sum_to, the softmax backward of ops/softmax.hpp):
//   SumTo/0:           a linear bias gradient, [4096, 512] -> [512] (attention tokens);
//   SumTo/1:           a conv bias gradient, [4, 128, 32, 32] -> [1, 128, 1, 1] (video U-Net);
//   Concat/0:          the TD3 critic's input, [256, 512] + [256, 64] + [256, 7] along dim 1;
//   Concat/1:          a U-Net skip, two [4, 128, 8, 16, 16] along dim 1;
//   Slice/0:           half the channels of [4, 256, 8, 16, 16] (dim 1, 0..128), copied;
//   IndexSelect/0:     1024 rows of [4096, 512] (dim 0);
//   SoftmaxBackward/0: attention probabilities [32, 256, 256] along the last dimension.
// Counter: GB/s (bytes read + written once, 4 per float).
#include "support/bench_main.hpp"

#include <vector>

#include "fec/core.hpp"

namespace {

void set_bytes(benchmark::State& state, double floats_moved) {
  state.counters["GB/s"] = benchmark::Counter(floats_moved * 4e-9, benchmark::Counter::kIsIterationInvariantRate);
}

struct SumToCase {
  fec::Shape from, to;
};
const SumToCase kSumTo[] = {{{4096, 512}, {512}}, {{4, 128, 32, 32}, {1, 128, 1, 1}}};

struct ConcatCase {
  std::vector<fec::Shape> parts;
  fec::index_t dim;
};
const ConcatCase kConcat[] = {{{{256, 512}, {256, 64}, {256, 7}}, 1},
                              {{{4, 128, 8, 16, 16}, {4, 128, 8, 16, 16}}, 1}};

const fec::Shape kSliceFrom = {4, 256, 8, 16, 16};
const fec::Shape kIndexFrom = {4096, 512};
constexpr fec::index_t kPicked = 1024;
const fec::Shape kSoftmax = {32, 256, 256};

std::vector<fec::index_t> picked_rows() {
  std::vector<fec::index_t> rows;
  for (fec::index_t i = 0; i < kPicked; ++i) rows.push_back((i * 2654435761LL) % kIndexFrom[0]);
  return rows;
}

double floats_in(const fec::Shape& s) { return static_cast<double>(fec::numel(s)); }

void BM_SumTo_Fec(benchmark::State& state) {
  const SumToCase& c = kSumTo[state.range(0)];
  fec::Generator g(0);
  const auto x = fec::randn<float>(c.from, g);
  for (auto _ : state) benchmark::DoNotOptimize(fec::kernels::sum_to(x, c.to).data());
  set_bytes(state, floats_in(c.from) + floats_in(c.to));
}
BENCHMARK(BM_SumTo_Fec)->MeasureProcessCPUTime()->DenseRange(0, 1)->Unit(benchmark::kMicrosecond);

void BM_Concat_Fec(benchmark::State& state) {
  const ConcatCase& c = kConcat[state.range(0)];
  fec::Generator g(0);
  std::vector<fec::Tensor<float>> parts;
  double floats = 0;
  for (const auto& s : c.parts) {
    parts.push_back(fec::randn<float>(s, g));
    floats += 2 * floats_in(s);
  }
  std::vector<const fec::Tensor<float>*> ptrs;
  for (const auto& p : parts) ptrs.push_back(&p);
  for (auto _ : state) benchmark::DoNotOptimize(fec::kernels::concat<float>(ptrs, c.dim).data());
  set_bytes(state, floats);
}
BENCHMARK(BM_Concat_Fec)->MeasureProcessCPUTime()->DenseRange(0, 1)->Unit(benchmark::kMicrosecond);

void BM_Slice_Fec(benchmark::State& state) {
  fec::Generator g(0);
  const auto x = fec::randn<float>(kSliceFrom, g);
  for (auto _ : state) benchmark::DoNotOptimize(fec::kernels::slice(x, 1, 0, 128, 1).data());
  set_bytes(state, floats_in(kSliceFrom));  // half read, half written
}
BENCHMARK(BM_Slice_Fec)->MeasureProcessCPUTime()->Arg(0)->Unit(benchmark::kMicrosecond);

void BM_IndexSelect_Fec(benchmark::State& state) {
  fec::Generator g(0);
  const auto x = fec::randn<float>(kIndexFrom, g);
  const auto rows = picked_rows();
  for (auto _ : state) benchmark::DoNotOptimize(fec::kernels::index_select(x, 0, rows).data());
  set_bytes(state, 2.0 * kPicked * kIndexFrom[1]);
}
BENCHMARK(BM_IndexSelect_Fec)->MeasureProcessCPUTime()->Arg(0)->Unit(benchmark::kMicrosecond);

void BM_SoftmaxBackward_Fec(benchmark::State& state) {
  fec::Generator g(0);
  const auto y = fec::ops::detail::softmax_forward(fec::randn<float>(kSoftmax, g), 2, false);
  const auto dy = fec::randn<float>(kSoftmax, g);
  for (auto _ : state) benchmark::DoNotOptimize(fec::ops::detail::softmax_backward(dy, y, 2, false).data());
  set_bytes(state, 3 * floats_in(kSoftmax));
}
BENCHMARK(BM_SoftmaxBackward_Fec)->MeasureProcessCPUTime()->Arg(0)->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
std::vector<int64_t> sizes(const fec::Shape& s) { return {s.begin(), s.end()}; }

void BM_SumTo_Torch(benchmark::State& state) {
  const SumToCase& c = kSumTo[state.range(0)];
  torch::manual_seed(0);
  const auto x = torch::randn(sizes(c.from));
  const auto to = sizes(c.to);
  for (auto _ : state) benchmark::DoNotOptimize(x.sum_to_size(to).data_ptr());
  set_bytes(state, floats_in(c.from) + floats_in(c.to));
}
BENCHMARK(BM_SumTo_Torch)->MeasureProcessCPUTime()->DenseRange(0, 1)->Unit(benchmark::kMicrosecond);

void BM_Concat_Torch(benchmark::State& state) {
  const ConcatCase& c = kConcat[state.range(0)];
  torch::manual_seed(0);
  std::vector<torch::Tensor> parts;
  double floats = 0;
  for (const auto& s : c.parts) {
    parts.push_back(torch::randn(sizes(s)));
    floats += 2 * floats_in(s);
  }
  for (auto _ : state) benchmark::DoNotOptimize(torch::cat(parts, c.dim).data_ptr());
  set_bytes(state, floats);
}
BENCHMARK(BM_Concat_Torch)->MeasureProcessCPUTime()->DenseRange(0, 1)->Unit(benchmark::kMicrosecond);

void BM_Slice_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  const auto x = torch::randn(sizes(kSliceFrom));
  for (auto _ : state) benchmark::DoNotOptimize(x.slice(1, 0, 128).contiguous().data_ptr());
  set_bytes(state, floats_in(kSliceFrom));
}
BENCHMARK(BM_Slice_Torch)->MeasureProcessCPUTime()->Arg(0)->Unit(benchmark::kMicrosecond);

void BM_IndexSelect_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  const auto x = torch::randn(sizes(kIndexFrom));
  const auto rows = picked_rows();
  const auto index = torch::tensor(std::vector<int64_t>(rows.begin(), rows.end()), torch::kLong);
  for (auto _ : state) benchmark::DoNotOptimize(torch::index_select(x, 0, index).data_ptr());
  set_bytes(state, 2.0 * kPicked * kIndexFrom[1]);
}
BENCHMARK(BM_IndexSelect_Torch)->MeasureProcessCPUTime()->Arg(0)->Unit(benchmark::kMicrosecond);

void BM_SoftmaxBackward_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  const auto y = torch::softmax(torch::randn(sizes(kSoftmax)), 2);
  const auto dy = torch::randn(sizes(kSoftmax));
  for (auto _ : state) benchmark::DoNotOptimize(torch::_softmax_backward_data(dy, y, 2, torch::kFloat).data_ptr());
  set_bytes(state, 3 * floats_in(kSoftmax));
}
BENCHMARK(BM_SoftmaxBackward_Torch)->MeasureProcessCPUTime()->Arg(0)->Unit(benchmark::kMicrosecond);
#endif

}  // namespace
// main() is in matmul_bench.cpp (one per program).
