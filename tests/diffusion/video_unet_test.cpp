// tests/diffusion/video_unet_test.cpp: diffusion::VideoUNet (video_unet.hpp) and its
// TextEncoder (text_encoder.hpp): shapes, the input arrangement, the zero-initialised
// context branch and temporal blocks, gradients reaching every parameter, the tokenizer and
// its padding mask, state-dict names and a safetensors round trip, a tiny overfit of the
// v-loss on one clip, and the refusals.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "fec/core/tensor_math.hpp"
#include "fec/diffusion/schedule.hpp"
#include "fec/diffusion/video_unet.hpp"
#include "fec/io/state_dict.hpp"
#include "fec/ops/loss.hpp"
#include "fec/optim/adam.hpp"
#include "diffusion/tiny_video_unet.hpp"
#include "support/expect_error.hpp"
#include "support/fixtures.hpp"
#include "support/threads.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
using fec::index_t;
using fec::Shape;
using fec::ShapeError;
using fec::Tensor;
using fec::ValueError;
using fec::Var;
using fec::diffusion::context_branch_input;
using fec::diffusion::EmptyPrompt;
using fec::diffusion::image_to_video_input;
using fec::diffusion::TextEncoder;
using fec::diffusion::VideoUNet;
using fec::diffusion::VideoUNetOptions;
using fec::diffusion::WordTokenizer;
using fec::testing::throws_with;
using fec::testing::tiny_video_unet;


Tensor<float> timesteps(std::vector<float> v) {
  Tensor<float> t = Tensor<float>::empty({static_cast<index_t>(v.size())});
  for (std::size_t i = 0; i < v.size(); ++i) t.data()[i] = v[i];
  return t;
}


double max_abs_diff(const Tensor<float>& a, const Tensor<float>& b) {
  double m = 0;
  for (index_t i = 0; i < a.numel(); ++i) m = std::max(m, std::abs(double(a.data()[i]) - double(b.data()[i])));
  return m;
}

// Sets every parameter whose name contains `part` to N(0, 0.1^2) values.
template <class M>
int perturb(M& model, const std::string& part, Generator& gen) {
  int count = 0;
  for (auto& [name, p] : fec::nn::named_parameters<float>(model))
    if (name.find(part) != std::string::npos) {
      p.mutable_value().copy_(fec::randn<float>(p.shape(), gen, 0.0, 0.1));
      ++count;
    }
  return count;
}

TEST(VideoUNet, OutputHasTheLatentShapeForAnyFrameCount) {
  Generator gen(1);
  const VideoUNet<float> net(tiny_video_unet(), gen);
  const auto text = net.encode_text({"open the drawer", "turn on the green light"});
  for (index_t frames : {1, 3, 5}) {
    const Var<float> noisy(fec::randn<float>({2, 2, frames, 4, 6}, gen));
    const Var<float> first(fec::randn<float>({2, 2, 4, 6}, gen));
    const Var<float> twin(fec::randn<float>({2, 2, frames, 4, 6}, gen));
    const Var<float> v = net.predict(noisy, timesteps({10, 900}), first, twin, text);
    EXPECT_EQ(v.shape(), Shape({2, 2, frames, 4, 6})) << "T=" << frames;
    for (float x : v.value().span()) ASSERT_TRUE(std::isfinite(x));
  }
}

TEST(VideoUNet, ImageToVideoInputPadsTheFirstFrameWithZerosOverTime) {
  Generator gen(2);
  const Tensor<float> noisy = fec::randn<float>({2, 3, 4, 2, 2}, gen);
  const Tensor<float> first = fec::randn<float>({2, 3, 2, 2}, gen);
  const Tensor<float> x = image_to_video_input(Var<float>(noisy), Var<float>(first)).value();
  ASSERT_EQ(x.shape(), Shape({2, 6, 4, 2, 2}));
  const index_t hw = 4;
  for (index_t n = 0; n < 2; ++n)
    for (index_t c = 0; c < 6; ++c)
      for (index_t t = 0; t < 4; ++t)
        for (index_t k = 0; k < hw; ++k) {
          const float got = x.data()[((n * 6 + c) * 4 + t) * hw + k];
          float want;
          if (c < 3) want = noisy.data()[((n * 3 + c) * 4 + t) * hw + k];
          else want = t == 0 ? first.data()[(n * 3 + (c - 3)) * hw + k] : 0.0f;
          ASSERT_EQ(got, want) << "n=" << n << " c=" << c << " t=" << t;
        }
  const Tensor<float> twin = fec::randn<float>({2, 3, 4, 2, 2}, gen);
  const Tensor<float> b = context_branch_input(Var<float>(noisy), Var<float>(twin)).value();
  ASSERT_EQ(b.shape(), Shape({2, 6, 4, 2, 2}));
  EXPECT_EQ(b.data()[3 * 16], twin.data()[0]);  // channel 3 of sample 0 is the twin's channel 0
  EXPECT_EQ(b.data()[0], noisy.data()[0]);
}

TEST(VideoUNet, BranchAddsExactlyNothingAtInitialisation) {
  for (index_t levels : {1, 2}) {
    Generator gen(3);
    VideoUNet<float> net(tiny_video_unet(true, levels), gen);
    const auto text = net.encode_text({"push the sliding door to the left side"});
    const Var<float> x(fec::randn<float>({1, 4, 3, 4, 4}, gen)), bx(fec::randn<float>({1, 4, 3, 4, 4}, gen));
    const Tensor<float> t = timesteps({500});
    const Tensor<float> alone = net.forward(x, t, text).value();
    EXPECT_TRUE(fec::bitwise_equal(alone, net.forward(x, t, text, bx).value())) << "branch_levels=" << levels;
    // The branch is wired in: once its projections are non-zero, it changes the output.
    ASSERT_EQ(perturb(net, "branch.proj", gen), 2 * levels);
    EXPECT_GT(max_abs_diff(alone, net.forward(x, t, text, bx).value()), 1e-4) << "branch_levels=" << levels;
    EXPECT_TRUE(fec::bitwise_equal(alone, net.forward(x, t, text).value()));  // the backbone alone is untouched
  }
}

TEST(VideoUNet, ThePromptReachesTheOutput) {
  Generator gen(13);
  const VideoUNet<float> net(tiny_video_unet(), gen);
  const Var<float> x(fec::randn<float>({1, 4, 2, 4, 4}, gen));
  const Tensor<float> t = timesteps({300});
  const Tensor<float> a = net.forward(x, t, net.encode_text({"open the drawer"})).value();
  EXPECT_GT(max_abs_diff(a, net.forward(x, t, net.encode_text({"close the drawer"})).value()), 1e-4);
  EXPECT_GT(max_abs_diff(a, net.forward(x, t, net.encode_text({"open the drawer"}, {true})).value()), 1e-4);
  // The null prompt: an empty prompt and a dropped one are the same input.
  EXPECT_TRUE(fec::bitwise_equal(net.forward(x, t, net.encode_text({""})).value(),
                   net.forward(x, t, net.encode_text({"open the drawer"}, {true})).value()));
}

TEST(VideoUNet, TemporalConvBlockIsTheIdentityAtInitialisation) {
  for (bool causal : {false, true}) {
    Generator gen(4);
    fec::diffusion::detail::TemporalConvBlock<float> block(8, 4, causal, gen);
    const Var<float> x(fec::randn<float>({2, 8, 5, 3, 3}, gen));
    EXPECT_TRUE(fec::bitwise_equal(block.forward(x).value(), x.value())) << "causal=" << causal;
    ASSERT_EQ(perturb(block, "conv2", gen), 2);
    EXPECT_GT(max_abs_diff(block.forward(x).value(), x.value()), 1e-3);
  }
  // Inside the model too: the temporal blocks' last convs start at zero.
  Generator gen(5);
  const VideoUNet<float> net(tiny_video_unet(), gen);
  int zero_convs = 0;
  for (const auto& [name, p] : fec::nn::named_parameters<float>(net))
    if (name.find("temporal.conv2") != std::string::npos) {
      ++zero_convs;
      for (float w : p.value().span()) ASSERT_EQ(w, 0.0f) << name;
    }
  EXPECT_EQ(zero_convs, 2 * (2 + 1 + 2 + 1));  // weight and bias of down x2, mid, up x2, branch x1
}

TEST(VideoUNet, GradientsReachEveryParameter) {
  Generator gen(6);
  VideoUNet<float> net(tiny_video_unet(true, 2), gen);
  // At initialisation the zero convs block the gradient of what lies before them (the
  // temporal blocks' first convs, the whole branch); give them values first.
  perturb(net, "temporal.conv2", gen);
  perturb(net, "branch.proj", gen);
  const auto text = net.encode_text({"close the drawer", "press the button to turn off the led light"});
  const Var<float> noisy(fec::randn<float>({2, 2, 3, 4, 4}, gen)), twin(fec::randn<float>({2, 2, 3, 4, 4}, gen));
  const Var<float> first(fec::randn<float>({2, 2, 4, 4}, gen)), target(fec::randn<float>({2, 2, 3, 4, 4}, gen));
  fec::mse_loss(net.predict(noisy, timesteps({3, 700}), first, twin, text), target).backward();
  int checked = 0;
  for (const auto& [name, p] : fec::nn::named_parameters<float>(net)) {
    ASSERT_TRUE(p.grad().defined()) << name;
    double s = 0;
    for (float g : p.grad().span()) s += std::abs(g);
    EXPECT_GT(s, 0.0) << name;
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

TEST(VideoUNet, StateDictNamesAndSafetensorsRoundTrip) {
  Generator gen(7);
  const VideoUNet<float> a(tiny_video_unet(), gen);
  const auto dict = fec::nn::state_dict<float>(a);
  for (const char* key :
       {"time.linear_1.weight", "time.linear_2.bias", "conv_in.weight", "down.0.res.conv1.weight",
        "down.0.res.temb_proj.weight", "down.0.temporal.conv2.weight", "down.0.downsample.weight",
        "down.1.res.shortcut.weight", "down.1.attn.attn1.in_proj_weight", "down.1.attn.attn2.in_proj_weight",
        "down.1.attn.attn_t.out_proj.weight", "down.1.attn.ff.fc1.weight", "mid.attn.norm5.weight",
        "up.1.res.shortcut.weight", "up.1.upsample.weight", "up.0.res.conv2.bias", "norm_out.weight",
        "conv_out.weight", "branch.conv_in.weight", "branch.down.0.res.conv1.weight", "branch.proj.0.weight",
        "text.token_embedding.weight", "text.position_embedding.weight", "text.layers.0.attn.in_proj_weight",
        "text.layers.0.ff.fc2.bias", "text.final_norm.weight"})
    EXPECT_TRUE(dict.count(key)) << key;
  EXPECT_FALSE(dict.count("down.0.attn.norm1.weight"));  // no attention at level 0
  // The branch starts as a copy of the backbone's first level.
  EXPECT_TRUE(fec::bitwise_equal(dict.at("branch.down.0.res.conv1.weight"), dict.at("down.0.res.conv1.weight")));
  EXPECT_TRUE(fec::bitwise_equal(dict.at("branch.conv_in.weight"), dict.at("conv_in.weight")));

  Generator gen2(8);
  const VideoUNet<float> plain(tiny_video_unet(false), gen2);
  for (const auto& [name, t] : fec::nn::state_dict<float>(plain)) EXPECT_NE(name.rfind("branch.", 0), 0u) << name;

  const auto path = std::filesystem::temp_directory_path() / ("fec_video_unet_" + std::to_string(::getpid()) +
                                                              ".safetensors");
  fec::io::save_state_dict<float>(path, a);
  VideoUNet<float> b(tiny_video_unet(), gen2);  // other weights
  const auto text = a.encode_text({"open the cabinet door"});
  const Var<float> x(fec::randn<float>({1, 4, 2, 4, 4}, gen));
  const Tensor<float> t = timesteps({250});
  EXPECT_FALSE(fec::bitwise_equal(a.forward(x, t, text).value(), b.forward(x, t, b.encode_text({"open the cabinet door"})).value()));
  fec::io::load_state_dict<float>(path, b);
  std::filesystem::remove(path);
  EXPECT_TRUE(fec::bitwise_equal(a.forward(x, t, text).value(), b.forward(x, t, b.encode_text({"open the cabinet door"})).value()));
}

TEST(TextEncoder, TokenizerCoversTheKitchenInstructions) {
  const WordTokenizer tok;
  // The kitchen's evaluation strings and training variants (examples/kitchen/kitchen/tasks.hpp).
  for (const char* s :
       {"pull the handle to open the drawer", "push the handle to close the drawer",
        "use the switch to turn on the light bulb", "use the switch to turn off the light bulb",
        "press the button to turn on the led light", "press the button to turn off the led light",
        "slide the block that it falls into the drawer", "push the sliding door to the left side",
        "close the left drawer", "open the cabinet door", "open the drawer", "pull the drawer", "close the drawer",
        "push the drawer", "turn on the yellow light", "move up the switch", "turn off the yellow light",
        "move down the switch", "turn on the green light", "turn off the green light",
        "push the block into the drawer", "move the sliding door to the left", "open the door"})
    for (index_t id : tok.encode_words(s)) EXPECT_GE(id, WordTokenizer::kFirstWord) << s;
  EXPECT_EQ(WordTokenizer::words("Open the  DRAWER, now!"), (std::vector<std::string>{"open", "the", "drawer", "now"}));
  const auto ids = tok.encode_words("open the drawer now");
  EXPECT_EQ(ids.back(), WordTokenizer::kUnk);
  EXPECT_EQ(ids[1], WordTokenizer::kFirstWord);  // "the" is word 0
  EXPECT_TRUE(tok.encode_words(" ,. ").empty());
}

TEST(TextEncoder, EmptyAndDroppedPromptsAreTheNullTokenAndPaddingIsMasked) {
  Generator gen(9);
  TextEncoder<float> enc({.dim = 16, .heads = 2, .layers = 2}, gen);
  const auto t = enc.tokenize({"", "open the drawer", "close the drawer"}, {false, false, true});
  EXPECT_EQ(t.length, 3);
  EXPECT_EQ(t.ids[0], WordTokenizer::kNull);
  EXPECT_EQ(t.ids[2 * 3], WordTokenizer::kNull);  // dropped
  EXPECT_EQ(t.padding, (std::vector<bool>{false, true, true, false, false, false, false, true, true}));
  // The padding mask keeps a short prompt's tokens what they are alone.
  const Tensor<float> alone = enc.encode({"close the drawer"}).tokens.value();
  const Tensor<float> batched = enc.encode({"close the drawer", "push the handle to close the drawer"}).tokens.value();
  ASSERT_EQ(batched.shape(), Shape({2, 7, 16}));
  double diff = 0;
  for (index_t i = 0; i < 3 * 16; ++i) diff = std::max(diff, double(std::abs(alone.data()[i] - batched.data()[i])));
  EXPECT_LT(diff, 1e-5);
  // An empty prompt, where the model requires one, is refused; a dropped prompt still encodes.
  TextEncoder<float> strict({.dim = 16, .heads = 2, .layers = 1, .empty_prompt = EmptyPrompt::error}, gen);
  EXPECT_TRUE(throws_with<ValueError>([&] { strict.tokenize({"open the drawer", "  "}); },
                                      {"TextEncoder::tokenize()", "prompt 1 is empty", "empty_prompt = error"}));
  EXPECT_EQ(strict.tokenize({""}, {true}).ids, (std::vector<index_t>{WordTokenizer::kNull}));
  std::string long_prompt;
  for (int i = 0; i < 17; ++i) long_prompt += "open ";
  EXPECT_TRUE(throws_with<ValueError>([&] { enc.tokenize({long_prompt}); }, {"prompt 0 has 17 words", "max_length=16"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { enc.tokenize({"a", "b"}, {true}); }, {"1 dropout flags for 2 prompts"}));
  const auto drops = fec::diffusion::prompt_dropout(1000, 0.05, gen);
  const auto dropped = std::count(drops.begin(), drops.end(), true);
  EXPECT_GT(dropped, 20);
  EXPECT_LT(dropped, 90);
}

TEST(VideoUNet, RefusesInputsThatDoNotMatchTheModel) {
  Generator gen(10);
  const VideoUNet<float> net(tiny_video_unet(), gen);
  const auto text = net.encode_text({"open the drawer"});
  const Tensor<float> t = timesteps({1});
  auto in = [&](Shape s) { return Var<float>(Tensor<float>::zeros(s)); };
  const char* call = "VideoUNet::forward()";
  EXPECT_TRUE(throws_with<ShapeError>([&] { net.forward(in({1, 3, 2, 4, 4}), t, text); },
                                      {call, "expected input [N, 4, T, H, W]", "latent_channels=2", "[1, 3, 2, 4, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { net.forward(in({1, 4, 2, 5, 4}), t, text); },
                                      {call, "divisible by 2", "H=5 W=4"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { net.forward(in({1, 4, 2, 4, 4}), timesteps({1, 2}), text); },
                                      {call, "expected timesteps [1]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { net.forward(in({2, 4, 2, 4, 4}), timesteps({1, 2}), text); },
                                      {call, "expected text tokens [2, L, 16]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { net.forward(in({1, 4, 2, 4, 4}), t, text, in({1, 4, 3, 4, 4})); },
                                      {call, "frame count mismatch", "T=2"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { context_branch_input(in({1, 2, 16, 4, 4}), in({1, 2, 12, 4, 4})); },
      {"context_branch_input()", "frame count mismatch", "T=16", "T=12"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { image_to_video_input(in({1, 2, 3, 4, 4}), in({1, 2, 4, 2})); },
                                      {"image_to_video_input()", "[1, 2, 4, 4]", "[1, 2, 4, 2]"}));
  Generator gen2(11);
  const VideoUNet<float> plain(tiny_video_unet(false), gen2);
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { plain.forward(in({1, 4, 2, 4, 4}), t, plain.encode_text({"x"}), in({1, 4, 2, 4, 4})); },
      {call, "no branch", "use_branch = false"}));
  auto make = [](VideoUNetOptions o) {
    return [o] {
      Generator g(0);
      VideoUNet<float> n(o, g);
    };
  };
  auto with = [](auto f) {
    VideoUNetOptions o = tiny_video_unet();
    f(o);
    return o;
  };
  EXPECT_TRUE(throws_with<ValueError>(make(with([](auto& o) { o.branch_levels = 3; })), {"branch_levels", "got 3"}));
  EXPECT_TRUE(throws_with<ValueError>(make(with([](auto& o) { o.branch_levels = 0; })), {"branch_levels", "got 0"}));
  EXPECT_TRUE(throws_with<ValueError>(make(with([](auto& o) { o.attention_levels = {2}; })),
                                      {"attention level 2 out of range for 2 levels"}));
  EXPECT_TRUE(throws_with<ValueError>(make(with([](auto& o) { o.channels = {8, 18}; })), {"norm_groups=4", "[8, 18]"}));
  EXPECT_TRUE(throws_with<ValueError>(make(with([](auto& o) { o.head_dim = 3; o.norm_groups = 1; })),
                                      {"head_dim=3", "width 16"}));
  EXPECT_TRUE(throws_with<ValueError>(make(with([](auto& o) { o.channels = {}; })), {"at least one level"}));
}

// gen_video_unet.py's OPTIONS.
template <class T>
VideoUNet<T> fixture_model() {
  VideoUNetOptions o;
  o.latent_channels = 2;
  o.channels = {4, 8};
  o.attention_levels = {1};
  o.norm_groups = 2;
  o.head_dim = 4;
  o.ff_mult = 2;
  o.branch_levels = 2;
  o.text.dim = 6;
  o.text.heads = 2;
  o.text.layers = 1;
  Generator gen(0);
  return VideoUNet<T>(o, gen);
}

// PyTorch parity of the whole model (text encoder, backbone, a two-level branch; every
// parameter non-zero) in double: the output and every parameter's gradient.
TEST(VideoUNet, MatchesThePyTorchReference) {
  const auto f = fec::testing::load_fixture<double>("diffusion/video_unet.safetensors");
  auto at = [&](const std::string& k) { return fec::testing::fixture_entry(f, k); };
  VideoUNet<double> net = fixture_model<double>();
  fec::nn::StateDict<double> state;
  for (const auto& [k, v] : f)
    if (k.rfind("state/", 0) == 0) state.emplace(k.substr(6), v);
  const auto report = fec::nn::load_state_dict(net, state, true);
  ASSERT_TRUE(report.missing.empty() && report.unexpected.empty() && report.mismatched.empty());
  const std::vector<std::string> prompts{"Open the drawer", "push the handle to close the drawer, please"};
  const auto tokens = net.text_encoder().tokenize(prompts);
  ASSERT_EQ(tokens.length, at("ids").shape()[1]);
  for (std::size_t i = 0; i < tokens.ids.size(); ++i) ASSERT_EQ(double(tokens.ids[i]), at("ids").data()[i]) << i;
  const auto text = net.text_encoder().forward(tokens);
  const Var<double> out = net.predict(Var<double>(at("noisy")), at("t"), Var<double>(at("first")),
                                      Var<double>(at("twin")), text);
  // The reference ran in float64 on the same float32 values; its results were rounded to float32.
  EXPECT_TRUE(fec::testing::allclose(out.value(), at("output"), 1e-6, 1e-7));
  out.backward(at("grad_output"));
  int checked = 0;
  for (const auto& [name, p] : fec::nn::named_parameters<double>(net)) {
    EXPECT_TRUE(fec::testing::allclose(p.grad(), at("grad/" + name), 1e-5, 1e-6)) << name;
    ++checked;
  }
  EXPECT_EQ(checked, static_cast<int>(state.size()));
}

// A tiny overfit: the v-loss on one clip (fixed prompt, first frame and twin) at fixed
// evaluation (t, noise) pairs falls well below its value at initialisation.
TEST(VideoUNet, OverfitsOneClip) {
  using fec::diffusion::NoiseSchedule;
  Generator gen(12);
  VideoUNet<float> net(tiny_video_unet(), gen);
  const NoiseSchedule sched({.beta_start = 0.00085, .beta_end = 0.012,
                             .beta_schedule = fec::diffusion::BetaSchedule::scaled_linear,
                             .rescale_zero_terminal_snr = true});
  // A smooth clip: a blob moving over 4 frames, 2 channels, 8x8.
  Tensor<float> x0 = Tensor<float>::empty({1, 2, 4, 8, 8});
  for (index_t c = 0; c < 2; ++c)
    for (index_t f = 0; f < 4; ++f)
      for (index_t i = 0; i < 8; ++i)
        for (index_t j = 0; j < 8; ++j) {
          const double d = std::hypot(i - 2.0 - f, j - 3.0 - 0.5 * c);
          x0.data()[((c * 4 + f) * 8 + i) * 8 + j] = static_cast<float>(std::exp(-d * d / 4.0) * 2.0 - 0.5);
        }
  Tensor<float> first = Tensor<float>::empty({1, 2, 8, 8});
  for (index_t c = 0; c < 2; ++c) std::copy_n(x0.data() + c * 4 * 64, 64, first.data() + c * 64);
  const Tensor<float> twin = x0 * 0.5f;
  auto loss_at = [&](index_t t, const Tensor<float>& noise) {
    const Tensor<float> xt = sched.add_noise(x0, noise, t);
    const Tensor<float> v = sched.velocity(x0, noise, t);
    return fec::mse_loss(net.predict(Var<float>(xt), timesteps({float(t)}), Var<float>(first), Var<float>(twin),
                                     net.encode_text({"open the drawer"})),
                         Var<float>(v));
  };
  std::vector<std::pair<index_t, Tensor<float>>> eval;
  for (index_t t : {100, 400, 700, 950}) eval.emplace_back(t, fec::randn<float>(x0.shape(), gen));
  auto eval_loss = [&] {
    fec::NoGradGuard ng;
    double s = 0;
    for (const auto& [t, noise] : eval) s += loss_at(t, noise).value().data()[0];
    return s / double(eval.size());
  };
  const double before = eval_loss();
  constexpr int kSteps = 300;
  fec::optim::Adam<float> opt(fec::nn::parameters<float>(net), {.lr = 2e-3});
  const auto start = std::chrono::steady_clock::now();
  // One thread: the tensors are too small to split, and on a busy 2-core machine OpenMP's
  // waiting threads cost far more than they save (measured there: 120 steps took 0.4 s on one
  // thread, 10.8 s on two).
  fec::testing::with_threads(1, [&] {
    for (int step = 0; step < kSteps; ++step) {
      const index_t t = static_cast<index_t>(gen.uniform01() * 1000) % 1000;
      opt.zero_grad();
      loss_at(t, fec::randn<float>(x0.shape(), gen)).backward();
      opt.step();
    }
  });
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double after = eval_loss();
  std::printf("overfit: v-loss %.4f -> %.4f in %d steps, %.2f s\n", before, after, kSteps, seconds);
  EXPECT_LT(after, 0.2 * before);  // measured: 0.620 -> 0.070
  EXPECT_LT(seconds, 10.0);
}

}  // namespace FEC_TEST_UNIT
