// ResNet-18: torchvision parity (reduced width, same topology and names), the full-width
// state-dict names and shapes, frozen / fine-tuned use, and bad input.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "fec/encoders/resnet.hpp"
#include "support/expect_error.hpp"
#include "support/fixtures.hpp"
#include "support/gradcheck.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Tensor;
using fec::Var;
using fec::encoders::ResNet18;
using fec::testing::allclose;
using fec::testing::fixture_entry;

/// The w4 fixture's model, weights loaded strictly.
ResNet18<float> fixture_model(const std::map<std::string, Tensor<float>>& fx) {
  fec::Generator gen(0);
  ResNet18<float> model({.width = 4}, gen);
  fec::nn::StateDict<float> state;
  for (const auto& [k, v] : fx)
    if (k.rfind("state.", 0) == 0) state.emplace(k.substr(6), v);
  const auto report = model.load_weights(state);
  EXPECT_TRUE(report.ok()) << report.to_string();
  EXPECT_EQ(report.loaded.size(), state.size());
  return model;
}

class ResNetParity : public ::testing::TestWithParam<std::string> {};

// Eval mode (frozen statistics), outputs and gradients against torchvision: relative 1e-4
// (the issue's bound for the encoder; 20 layers of float accumulation in different orders).
TEST_P(ResNetParity, EvalForwardAndBackwardMatchTorchvision) {
  const auto fx = fec::testing::load_fixture<float>("encoders/resnet18_w4.safetensors");
  ResNet18<float> model = fixture_model(fx);
  fec::nn::eval<float>(model);
  const std::string tag = "eval_" + GetParam();
  const Var<float> x = fec::param(fixture_entry(fx, tag + ".input").clone());
  const Var<float> y = model(x);
  EXPECT_TRUE(allclose(y.value(), fixture_entry(fx, tag + ".output"), 1e-4));
  y.backward(fixture_entry(fx, tag + ".upstream"));
  EXPECT_TRUE(allclose(x.grad(), fixture_entry(fx, tag + ".input_grad"), 1e-4, 1e-5));
  const auto params = fec::nn::named_parameters<float>(model);
  auto grad_of = [&](const std::string& name) {
    for (const auto& [n, p] : params)
      if (n == name) return p.grad();
    throw std::runtime_error("no parameter " + name);
  };
  EXPECT_TRUE(allclose(grad_of("conv1.weight"), fixture_entry(fx, tag + ".conv1_weight_grad"), 1e-4, 1e-5));
  EXPECT_TRUE(allclose(grad_of("layer4.1.conv2.weight"), fixture_entry(fx, tag + ".layer4_1_conv2_weight_grad"), 1e-4,
                       1e-5));
}
INSTANTIATE_TEST_SUITE_P(Sizes, ResNetParity, ::testing::Values("64", "40x48"));

TEST(ResNet, TrainingModeUsesBatchStatisticsAndUpdatesRunningOnes) {
  const auto fx = fec::testing::load_fixture<float>("encoders/resnet18_w4.safetensors");
  ResNet18<float> model = fixture_model(fx);
  fec::nn::train<float>(model);
  const Var<float> y = model(Var<float>(fixture_entry(fx, "train_64.input")));
  EXPECT_TRUE(allclose(y.value(), fixture_entry(fx, "train_64.output"), 1e-4));
  const auto buffers = fec::nn::named_buffers<float>(model);
  for (const auto& [n, b] : buffers) {
    if (n == "bn1.running_mean") {
      EXPECT_TRUE(allclose(b, fixture_entry(fx, "train_64.bn1_running_mean_after"), 1e-5));
    } else if (n == "bn1.running_var") {
      EXPECT_TRUE(allclose(b, fixture_entry(fx, "train_64.bn1_running_var_after"), 1e-5));
    } else if (n == "bn1.num_batches_tracked") {
      EXPECT_EQ(b.item(), 8.0f);
    }
  }
}

// The full-width model has exactly torchvision resnet18's state-dict keys and shapes, so
// exported ImageNet weights load strictly.
TEST(ResNet, FullWidthStateDictMatchesTorchvisionNamesAndShapes) {
  const auto shapes = fec::testing::load_fixture<double>("encoders/resnet18_torchvision_shapes.safetensors");
  fec::Generator gen(0);
  ResNet18<float> model({.fc = true}, gen);
  const auto state = fec::nn::state_dict<float>(model);
  ASSERT_EQ(state.size(), shapes.size());
  fec::nn::StateDict<float> zeros;
  for (const auto& [name, shape_tensor] : shapes) {
    fec::Shape shape;
    for (double s : shape_tensor.span()) shape.push_back(static_cast<fec::index_t>(s));
    ASSERT_TRUE(state.count(name)) << "fec has no " << name;
    EXPECT_EQ(state.at(name).shape(), shape) << name;
    zeros.emplace(name, Tensor<float>::zeros(shape));
  }
  EXPECT_TRUE(model.load_weights(zeros).ok());
  EXPECT_EQ(fec::nn::num_parameters<float>(model), 11689512);  // torchvision's resnet18 count
  // Without fc the file's fc.* keys are dropped and the rest still loads strictly.
  ResNet18<float> trunk({}, gen);
  EXPECT_TRUE(trunk.load_weights(zeros).ok());
  EXPECT_EQ(trunk.embedding_dim(), 512);
}

TEST(ResNet, StrictLoadingReportsEveryProblemAtOnce) {
  fec::Generator gen(0);
  ResNet18<float> model({.width = 4}, gen);
  auto state = fec::nn::state_dict<float>(model);
  state.erase("layer1.0.bn1.running_var");
  state["layer9.weight"] = Tensor<float>::zeros({1});
  state["conv1.weight"] = Tensor<float>::zeros({4, 3, 3, 3});
  try {
    model.load_weights(state);
    FAIL() << "expected a ValueError";
  } catch (const fec::ValueError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("layer1.0.bn1.running_var"), std::string::npos) << m;
    EXPECT_NE(m.find("layer9.weight"), std::string::npos) << m;
    EXPECT_NE(m.find("conv1.weight (module [4, 3, 7, 7], file [4, 3, 3, 3])"), std::string::npos) << m;
  }
}

/// A file in the system temp directory, removed at scope exit.
struct TempFile {
  std::filesystem::path path;
  explicit TempFile(const std::string& name)
      : path(std::filesystem::temp_directory_path() / ("fec_resnet_" + std::to_string(::getpid()) + "_" + name)) {}
  ~TempFile() {
    std::error_code ec;
    std::filesystem::remove(path, ec);
  }
};

/// The w4 fixture's torchvision state dict.
fec::nn::StateDict<float> fixture_state() {
  const auto fx = fec::testing::load_fixture<float>("encoders/resnet18_w4.safetensors");
  fec::nn::StateDict<float> state;
  for (const auto& [k, v] : fx)
    if (k.rfind("state.", 0) == 0) state.emplace(k.substr(6), v);
  return state;
}

TEST(ResNet, FloatOnlyStateDictWithoutNumBatchesTrackedLoadsStrictlyAsInTorch) {
  // What `{k: v for k, v in sd.items() if v.is_floating_point()}` saves: no counters.
  auto state = fixture_state();
  const std::size_t counters = std::erase_if(state, [](const auto& kv) {
    return kv.first.ends_with(".num_batches_tracked");
  });
  ASSERT_EQ(counters, 20u);  // one per BatchNorm2d of ResNet-18
  const TempFile file("float_only.safetensors");
  fec::io::save_tensors<float>(file.path, state);

  fec::Generator gen(0);
  ResNet18<float> model({.width = 4}, gen);
  for (auto& [name, t] : fec::nn::named_buffers<float>(model))
    if (name.ends_with("num_batches_tracked")) t.fill_(7.0f);
  const auto report = model.load_weights(file.path);  // strict, as torch's load_state_dict
  EXPECT_TRUE(report.ok()) << report.to_string();
  int zeroed = 0;
  for (const auto& [name, t] : fec::nn::named_buffers<float>(model))
    if (name.ends_with("num_batches_tracked")) {
      EXPECT_EQ(t.item(), 0.0f) << name;  // torch (Debian's 1.13) fills the counter in as 0
      ++zeroed;
    }
  EXPECT_EQ(zeroed, 20);
  EXPECT_TRUE(fec::bitwise_equal(fec::nn::state_dict<float>(model).at("layer3.1.bn2.running_var"),
                                 state.at("layer3.1.bn2.running_var")));
}

TEST(ResNet, NonStrictLoadWeightsLoadsWhatFitsAndReturnsTheReport) {
  auto state = fixture_state();
  state.erase("layer1.0.conv1.weight");
  state["layer2.0.bn1.weight"] = Tensor<float>::zeros({3});  // mis-shaped (module [8])
  state["head.weight"] = Tensor<float>::zeros({2});
  fec::Generator gen(1);
  ResNet18<float> model({.width = 4}, gen);
  const auto before = fec::nn::state_dict<float>(model);
  EXPECT_THROW(model.load_weights(state), fec::ValueError);  // strict by default
  EXPECT_TRUE(fec::bitwise_equal(fec::nn::state_dict<float>(model).at("conv1.weight"), before.at("conv1.weight")));

  const TempFile file("misfit.safetensors");
  fec::io::save_tensors<float>(file.path, state);
  const auto report = model.load_weights(file.path, /*strict=*/false);
  EXPECT_FALSE(report.ok());
  EXPECT_EQ(report.missing, std::vector<std::string>{"layer1.0.conv1.weight"});
  EXPECT_EQ(report.unexpected, std::vector<std::string>{"head.weight"});
  ASSERT_EQ(report.mismatched.size(), 1u);
  EXPECT_EQ(report.mismatched[0].name, "layer2.0.bn1.weight");
  EXPECT_EQ(report.loaded.size(), before.size() - 2);
  const auto after = fec::nn::state_dict<float>(model);
  EXPECT_TRUE(fec::bitwise_equal(after.at("conv1.weight"), state.at("conv1.weight")));  // loaded
  EXPECT_TRUE(fec::bitwise_equal(after.at("layer1.0.conv1.weight"), before.at("layer1.0.conv1.weight")));
  EXPECT_TRUE(fec::bitwise_equal(after.at("layer2.0.bn1.weight"), before.at("layer2.0.bn1.weight")));
}

TEST(ResNet, WeightsFileWithAnOverflowingShapeIsParseErrorNamingFileAndEntry) {
  const TempFile file("overflow.safetensors");
  const std::string header =
      R"({"conv1.weight":{"dtype":"F32","shape":[4611686018427387904,2,0],"data_offsets":[0,0]}})";
  {
    std::ofstream out(file.path, std::ios::binary);
    std::uint64_t n = header.size();
    for (int i = 0; i < 8; ++i) out.put(static_cast<char>((n >> (8 * i)) & 0xff));
    out << header;
  }
  fec::Generator gen(2);
  ResNet18<float> model({.width = 4}, gen);
  EXPECT_TRUE(fec::testing::throws_with<fec::ParseError>([&] { model.load_weights(file.path, false); },
                                                         {file.path.string(), "'conv1.weight'", "overflows"}));
}

TEST(ResNet, FrozenUseHasNoParameterGradientsAndFixedStatistics) {
  fec::Generator gen(1);
  ResNet18<float> model({.width = 4}, gen);
  model.freeze();
  EXPECT_FALSE(model.is_training());
  const auto before = fec::nn::state_dict<float>(model);
  const Var<float> x = fec::param(fec::rand_uniform<float>({2, 3, 32, 32}, gen));
  fec::sum(model(x)).backward();
  EXPECT_TRUE(x.grad().defined());  // gradients still reach the input
  for (const auto& [n, p] : fec::nn::named_parameters<float>(model)) EXPECT_FALSE(p.grad().defined()) << n;
  for (const auto& [n, t] : fec::nn::state_dict<float>(model)) EXPECT_TRUE(fec::bitwise_equal(t, before.at(n))) << n;
  model.unfreeze();
  EXPECT_TRUE(model.is_training());
  fec::sum(model(x)).backward();
  for (const auto& [n, p] : fec::nn::named_parameters<float>(model)) EXPECT_TRUE(p.grad().defined()) << n;
}

TEST(ResNet, SameSeedSameWeightsAndOutputs) {
  fec::Generator g1(5), g2(5);
  ResNet18<float> a({.width = 4}, g1), b({.width = 4}, g2);
  fec::nn::eval<float>(a);
  fec::nn::eval<float>(b);
  fec::Generator gx(6);
  const Var<float> x(fec::rand_uniform<float>({1, 3, 48, 48}, gx));
  EXPECT_TRUE(fec::bitwise_equal(a(x).value(), b(x).value()));
}

TEST(ResNet, GradientCheckInDouble) {
  fec::Generator gen(2);
  ResNet18<double> model({.width = 2}, gen);
  fec::nn::eval<double>(model);
  fec::testing::GradCheckOptions opt;
  opt.max_checks_per_input = 12;
  opt.rtol = 1e-3;
  EXPECT_TRUE(fec::testing::gradcheck([&](const std::vector<Var<double>>& x) { return model(x[0]); },
                                      {fec::rand_uniform<double>({1, 3, 32, 32}, gen)}, opt));
}

TEST(ResNet, BadInputNamesTheCallAndShape) {
  fec::Generator gen(0);
  ResNet18<float> model({.width = 4}, gen);
  auto expect_shape_error = [&](fec::Shape shape, const std::string& needle) {
    try {
      model(Var<float>(Tensor<float>::zeros(shape)));
      FAIL() << "expected ShapeError for " << fec::to_string(shape);
    } catch (const fec::ShapeError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("ResNet18::forward()"), std::string::npos) << m;
      EXPECT_NE(m.find(needle), std::string::npos) << m;
    }
  };
  expect_shape_error({3, 64, 64}, "[3, 64, 64]");
  expect_shape_error({1, 1, 64, 64}, "[1, 1, 64, 64]");
  expect_shape_error({1, 3, 16, 64}, "at least 32x32");
  EXPECT_THROW(ResNet18<float>({.in_channels = 1}, gen), fec::ValueError);  // ImageNet stats need RGB
}

}  // namespace FEC_TEST_UNIT
