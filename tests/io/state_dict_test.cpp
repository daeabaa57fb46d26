// Tests of fec/io/state_dict.hpp: a module's state dict through a safetensors file: exact
// round trip (parameters and buffers, metadata, stored dtype), strict loading reporting
// missing, unexpected and mis-shaped keys in one error naming the file (module unchanged),
// non-strict loading returning the report, unreadable files; a float-only state dict from
// PyTorch (no num_batches_tracked) loading strictly as in torch; shapes that overflow.
#include "fec/io/state_dict.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "checkpoint_test_model.hpp"
#include "io_test_util.hpp"
#include "support/expect_error.hpp"

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using test::Net;
using test::TempDir;
using testing::throws_with;

template <std::floating_point T>
bool same_state(const nn::StateDict<T>& a, const nn::StateDict<T>& b) {
  if (a.size() != b.size()) return false;
  for (const auto& [name, t] : a) {
    auto it = b.find(name);
    if (it == b.end() || !bitwise_equal(t, it->second)) return false;
  }
  return true;
}

/// A net whose buffers are not at their initial values (BatchNorm has seen batches).
template <std::floating_point T>
Net<T> trained_net(std::uint64_t seed) {
  Generator gen(seed);
  Net<T> net(gen);
  for (int i = 0; i < 3; ++i) (void)net.forward(Var<T>(randn<T>({8, 6}, gen)));
  return net;
}

TEST(StateDictFile, RoundTripIsExactWithPyTorchNamesAndMetadata) {
  TempDir dir;
  const auto path = dir / "net.safetensors";
  const Net<float> a = trained_net<float>(1);
  save_state_dict<float>(path, a, {{"format", "pt"}});

  const auto file = SafetensorsFile::open(path);
  EXPECT_EQ(file.names(), (std::vector<std::string>{"bn.bias", "bn.num_batches_tracked", "bn.running_mean",
                                                    "bn.running_var", "bn.weight", "fc1.bias", "fc1.weight",
                                                    "fc2.bias", "fc2.weight"}));
  EXPECT_EQ(file.entry("fc1.weight").dtype, Dtype::f32);
  EXPECT_EQ(file.metadata().at("format"), "pt");

  Generator other(99);
  Net<float> b(other);
  ASSERT_FALSE(same_state(nn::state_dict<float>(a), nn::state_dict<float>(b)));
  const nn::LoadReport report = load_state_dict<float>(path, b);
  EXPECT_TRUE(report.ok());
  EXPECT_EQ(report.loaded.size(), 9u);
  EXPECT_TRUE(same_state(nn::state_dict<float>(a), nn::state_dict<float>(b)));
  EXPECT_EQ(b.bn.num_batches_tracked().value().item(), 3.0f);
}

TEST(StateDictFile, StoredDtypeIsConvertedOnLoad) {
  TempDir dir;
  const auto path = dir / "net64.safetensors";
  const Net<float> a = trained_net<float>(2);
  save_state_dict<float>(path, a, {}, Dtype::f64);  // float -> double is exact, and back
  EXPECT_EQ(SafetensorsFile::open(path).entry("fc2.weight").dtype, Dtype::f64);
  Generator g(5);
  Net<double> wide(g);
  load_state_dict<double>(path, wide);
  Net<float> back(g);
  load_state_dict<float>(path, back);
  EXPECT_TRUE(same_state(nn::state_dict<float>(a), nn::state_dict<float>(back)));
  EXPECT_EQ(wide.fc1.weight().value()[7], static_cast<double>(a.fc1.weight().value()[7]));
}

/// The file of `net`'s state with fc1.bias dropped, an extra key and fc2.weight reshaped.
template <std::floating_point T>
void write_misfit(const std::filesystem::path& path, const Net<T>& net) {
  nn::StateDict<T> d = nn::state_dict<T>(net);
  d.erase("fc1.bias");
  d.emplace("head.weight", Tensor<T>::zeros({2, 2}));
  d["fc2.weight"] = Tensor<T>::zeros({3, 5});
  save_tensors<T>(path, d);
}

TEST(StateDictFile, StrictReportsAllThreeKindsInOneErrorNamingTheFileAndChangesNothing) {
  TempDir dir;
  const auto path = dir / "misfit.safetensors";
  write_misfit(path, trained_net<float>(3));
  Net<float> target = trained_net<float>(4);
  const auto before = nn::state_dict<float>(target);
  EXPECT_TRUE(throws_with<ValueError>([&] { load_state_dict<float>(path, target); },
                                      {"io::load_state_dict()", path.string(), "missing keys (1): fc1.bias",
                                       "unexpected keys (1): head.weight",
                                       "mis-shaped keys (1): fc2.weight (module [3, 24], file [3, 5])"}));
  EXPECT_TRUE(same_state(before, nn::state_dict<float>(target)));
}

TEST(StateDictFile, NonStrictLoadsWhatFitsAndReturnsTheReport) {
  TempDir dir;
  const auto path = dir / "misfit.safetensors";
  const Net<double> source = trained_net<double>(5);
  write_misfit(path, source);
  Net<double> target = trained_net<double>(6);
  const Tensor<double> fc1_bias = target.fc1.bias().value().clone();
  const Tensor<double> fc2_weight = target.fc2.weight().value().clone();

  const nn::LoadReport r = load_state_dict<double>(path, target, /*strict=*/false);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.missing, std::vector<std::string>{"fc1.bias"});
  EXPECT_EQ(r.unexpected, std::vector<std::string>{"head.weight"});
  ASSERT_EQ(r.mismatched.size(), 1u);
  EXPECT_EQ(r.mismatched[0].name, "fc2.weight");
  EXPECT_EQ(r.mismatched[0].expected, (Shape{3, 24}));
  EXPECT_EQ(r.mismatched[0].got, (Shape{3, 5}));
  EXPECT_EQ(r.loaded.size(), 7u);
  // What fits is loaded; what does not keeps the module's own values.
  EXPECT_TRUE(bitwise_equal(target.fc1.weight().value(), source.fc1.weight().value()));
  EXPECT_TRUE(bitwise_equal(target.bn.running_var().value(), source.bn.running_var().value()));
  EXPECT_TRUE(bitwise_equal(target.fc1.bias().value(), fc1_bias));
  EXPECT_TRUE(bitwise_equal(target.fc2.weight().value(), fc2_weight));
}

TEST(StateDictFile, UnreadableFilesAreIoOrParseErrorsNamingTheFile) {
  TempDir dir;
  Net<float> net = trained_net<float>(7);
  const auto missing = dir / "nope.safetensors";
  EXPECT_TRUE(throws_with<IoError>([&] { load_state_dict<float>(missing, net); }, {missing.string()}));
  const auto junk = dir / "junk.safetensors";
  test::write_file(junk, test::raw_file("{not json", 0));
  EXPECT_TRUE(throws_with<ParseError>([&] { load_state_dict<float>(junk, net); }, {junk.string()}));
  // Writing into a directory that does not exist fails before anything is written.
  EXPECT_TRUE(throws_with<IoError>([&] { save_state_dict<float>(dir / "no" / "such.safetensors", net); },
                                   {"no/such.safetensors"}));
}

TEST(StateDictFile, PyTorchFloatOnlyStateDictLoadsStrictlyAsInTorch) {
  // Written by tests/io/make_fixture.py: torch's Net, saved without bn.num_batches_tracked.
  const std::string dir = std::string(FEC_TEST_DATA_DIR) + "/io/";
  const auto path = dir + "torch_float_only.safetensors";
  ASSERT_FALSE(SafetensorsFile::open(path).contains("bn.num_batches_tracked"));
  const auto golden = load_tensors<float>(dir + "torch_float_only_golden.safetensors");

  Net<float> net = trained_net<float>(8);  // its counter is 3, like torch's fresh module's 5: not 0
  ASSERT_NE(net.bn.num_batches_tracked().value().item(), 0.0f);
  const nn::LoadReport report = load_state_dict<float>(path, net);  // strict
  EXPECT_TRUE(report.ok()) << report.to_string();
  EXPECT_EQ(report.loaded.size(), 9u);  // the counter counts as loaded, as in torch
  // torch leaves the counter at 0 after that load; so does fec.
  EXPECT_EQ(net.bn.num_batches_tracked().value().item(), golden.at("num_batches_tracked_after_load").item());
  EXPECT_EQ(net.bn.num_batches_tracked().value().item(), 0.0f);
  // The weights and running statistics are torch's: the eval output matches.
  nn::eval<float>(net);
  const Tensor<float> y = net.forward(Var<float>(golden.at("input"))).value();
  const Tensor<float>& want = golden.at("output");
  ASSERT_EQ(y.shape(), want.shape());
  for (index_t i = 0; i < y.numel(); ++i) EXPECT_NEAR(y[i], want[i], 1e-5f * (1.0f + std::abs(want[i]))) << i;

  // Only the counter is filled in: any other missing key is still refused.
  TempDir tmp;
  auto dict = load_tensors<float>(path);
  dict.erase("bn.running_var");
  const auto partial = tmp / "partial.safetensors";
  save_tensors<float>(partial, dict);
  EXPECT_TRUE(throws_with<ValueError>([&] { load_state_dict<float>(partial, net); },
                                      {partial.string(), "missing keys (1): bn.running_var"}));
  // A counter that is in the file is loaded as it is.
  save_state_dict<float>(tmp / "full.safetensors", trained_net<float>(9));
  load_state_dict<float>(tmp / "full.safetensors", net);
  EXPECT_EQ(net.bn.num_batches_tracked().value().item(), 3.0f);
}

TEST(StateDictFile, FillMissingNumBatchesTrackedAddsOnlyAbsentCounters) {
  Net<double> net = trained_net<double>(10);
  nn::StateDict<double> dict;
  EXPECT_EQ(fill_missing_num_batches_tracked<double>(net, dict), std::vector<std::string>{"bn.num_batches_tracked"});
  ASSERT_EQ(dict.size(), 1u);
  EXPECT_EQ(dict.at("bn.num_batches_tracked").shape(), Shape{});
  EXPECT_EQ(dict.at("bn.num_batches_tracked").item(), 0.0);
  dict.at("bn.num_batches_tracked").fill_(4.0);
  EXPECT_TRUE(fill_missing_num_batches_tracked<double>(net, dict).empty());  // present: untouched
  EXPECT_EQ(dict.at("bn.num_batches_tracked").item(), 4.0);
}

TEST(StateDictFile, EntryWhoseShapeOverflowsIsParseErrorNamingFileAndEntry) {
  // [2^62, 2, 0] is a zero-byte entry whose shape product overflows int64: refused when
  // the header is read, before any Tensor is made of it.
  TempDir dir;
  const auto path = dir / "overflow.safetensors";
  test::write_file(path, test::raw_file(
                             R"({"fc1.weight":{"dtype":"F32","shape":[4611686018427387904,2,0],"data_offsets":[0,0]}})", 0));
  Net<float> net = trained_net<float>(11);
  const auto before = nn::state_dict<float>(net);
  EXPECT_TRUE(throws_with<ParseError>([&] { load_state_dict<float>(path, net, /*strict=*/false); },
                                      {path.string(), "'fc1.weight'", "overflows a 64-bit element count"}));
  EXPECT_TRUE(throws_with<ParseError>([&] { (void)load_tensors<double>(path); }, {path.string(), "'fc1.weight'"}));
  EXPECT_TRUE(same_state(before, nn::state_dict<float>(net)));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io
