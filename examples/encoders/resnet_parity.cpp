// fec_resnet_parity: runs fec's ResNet-18 (eval mode, no fc) on the inputs of a safetensors
// file with torchvision weights and writes the embeddings, for
// tests/fixtures/compare_resnet18_full.py (which makes both files and compares).
//
//   fec_resnet_parity --weights w.safetensors --inputs in.safetensors --out out.safetensors
#include <CLI/CLI.hpp>
#include <cstdio>

#include "fec/encoders/resnet.hpp"
#include "fec/io/tensor_file.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Embed the inputs of a safetensors file with a torchvision-weighted ResNet-18"};
  std::string weights, inputs, out;
  app.add_option("--weights", weights, "torchvision resnet18 state dict (safetensors)")->required();
  app.add_option("--inputs", inputs, "tensors [N, 3, H, W] in [0, 1], any names")->required();
  app.add_option("--out", out, "where the embeddings go, under the same names")->required();
  CLI11_PARSE(app, argc, argv);
  try {
    fec::Generator gen(0);
    fec::encoders::ResNet18<float> model({}, gen);
    model.load_weights(std::filesystem::path(weights));
    model.freeze();
    fec::NoGradGuard no_grad;
    std::map<std::string, fec::Tensor<float>> results;
    for (const auto& [name, x] : fec::io::load_tensors<float>(inputs)) results.emplace(name, model(fec::Var<float>(x)).value());
    fec::io::save_tensors(out, results);
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "fec_resnet_parity: %s\n", e.what());
    return 1;
  }
  return 0;
}
