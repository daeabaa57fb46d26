// fec/nn/init.hpp: parameter initialisers with torch.nn.init's definitions:
// fan computation, gains, uniform/normal, kaiming (He) and xavier (Glorot), orthogonal,
// constants. Each fills a tensor in place from an explicit Generator.
#pragma once

#include <cmath>
#include <string_view>

#include <Eigen/QR>

#include "fec/core/random.hpp"
#include "fec/core/tensor.hpp"

namespace fec::nn::init {

/// (fan_in, fan_out) as torch computes them: dims 1 and 0 times the receptive field.
template <std::floating_point T>
std::pair<index_t, index_t> fan_in_and_fan_out(const Tensor<T>& t) {
  FEC_CHECK(t.dim() >= 2, ShapeError, "init: fan in and fan out need rank >= 2, got ", to_string(t.shape()));
  index_t receptive = 1;
  for (index_t d = 2; d < t.dim(); ++d) receptive *= t.shape()[d];
  return {t.shape()[1] * receptive, t.shape()[0] * receptive};
}

enum class Nonlinearity { linear, sigmoid, tanh, relu, leaky_relu };

/// torch.nn.init.calculate_gain.
inline double gain(Nonlinearity nl, double param = 0.01) {
  switch (nl) {
    case Nonlinearity::linear:
    case Nonlinearity::sigmoid: return 1.0;
    case Nonlinearity::tanh: return 5.0 / 3.0;
    case Nonlinearity::relu: return std::sqrt(2.0);
    case Nonlinearity::leaky_relu: return std::sqrt(2.0 / (1.0 + param * param));
  }
  return 1.0;
}

enum class FanMode { fan_in, fan_out };

template <std::floating_point T>
void uniform_(Tensor<T>& t, Generator& gen, double lo, double hi) {
  for (auto& v : t.span()) v = static_cast<T>(gen.uniform(lo, hi));
}
template <std::floating_point T>
void normal_(Tensor<T>& t, Generator& gen, double mean, double stddev) {
  for (auto& v : t.span()) v = static_cast<T>(gen.normal(mean, stddev));
}
template <std::floating_point T>
void constant_(Tensor<T>& t, double value) {
  t.fill_(static_cast<T>(value));
}
template <std::floating_point T>
void zeros_(Tensor<T>& t) {
  t.zero_();
}
template <std::floating_point T>
void ones_(Tensor<T>& t) {
  t.fill_(T(1));
}

/// He uniform: U(-b, b), b = gain * sqrt(3 / fan). torch's default for Linear/Conv weights
/// is kaiming_uniform_(a = sqrt(5), LeakyRelu) = U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
template <std::floating_point T>
void kaiming_uniform_(Tensor<T>& t, Generator& gen, double a = 0.0, FanMode mode = FanMode::fan_in,
                      Nonlinearity nl = Nonlinearity::leaky_relu) {
  const auto [fan_in, fan_out] = fan_in_and_fan_out(t);
  const double fan = static_cast<double>(mode == FanMode::fan_in ? fan_in : fan_out);
  const double bound = std::sqrt(3.0) * gain(nl, a) / std::sqrt(fan);
  uniform_(t, gen, -bound, bound);
}
/// He normal: N(0, gain / sqrt(fan)).
template <std::floating_point T>
void kaiming_normal_(Tensor<T>& t, Generator& gen, double a = 0.0, FanMode mode = FanMode::fan_in,
                     Nonlinearity nl = Nonlinearity::leaky_relu) {
  const auto [fan_in, fan_out] = fan_in_and_fan_out(t);
  const double fan = static_cast<double>(mode == FanMode::fan_in ? fan_in : fan_out);
  normal_(t, gen, 0.0, gain(nl, a) / std::sqrt(fan));
}
/// Glorot uniform: U(-b, b), b = gain * sqrt(6 / (fan_in + fan_out)).
template <std::floating_point T>
void xavier_uniform_(Tensor<T>& t, Generator& gen, double g = 1.0) {
  const auto [fan_in, fan_out] = fan_in_and_fan_out(t);
  const double bound = g * std::sqrt(6.0 / static_cast<double>(fan_in + fan_out));
  uniform_(t, gen, -bound, bound);
}
/// Glorot normal: N(0, gain * sqrt(2 / (fan_in + fan_out))).
template <std::floating_point T>
void xavier_normal_(Tensor<T>& t, Generator& gen, double g = 1.0) {
  const auto [fan_in, fan_out] = fan_in_and_fan_out(t);
  normal_(t, gen, 0.0, g * std::sqrt(2.0 / static_cast<double>(fan_in + fan_out)));
}
/// A (semi-)orthogonal matrix from the QR decomposition of a normal matrix, with the
/// signs of R's diagonal folded in (torch's recipe); dims after the first are flattened.
template <std::floating_point T>
void orthogonal_(Tensor<T>& t, Generator& gen, double g = 1.0) {
  FEC_CHECK(t.dim() >= 2, ShapeError, "orthogonal_(): needs rank >= 2, got ", to_string(t.shape()));
  const index_t rows = t.shape()[0], cols = t.numel() / rows;
  const bool tall = rows >= cols;
  const index_t r = tall ? rows : cols, c = tall ? cols : rows;
  Eigen::MatrixXd a(r, c);
  for (index_t i = 0; i < r; ++i)
    for (index_t j = 0; j < c; ++j) a(i, j) = gen.normal();
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
  Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(r, c);
  const Eigen::MatrixXd& rr = qr.matrixQR();
  for (index_t j = 0; j < c; ++j)
    if (rr(j, j) < 0) q.col(j) = -q.col(j);
  for (index_t i = 0; i < rows; ++i)
    for (index_t j = 0; j < cols; ++j) t[i * cols + j] = static_cast<T>(g * (tall ? q(i, j) : q(j, i)));
}

}  // namespace fec::nn::init
