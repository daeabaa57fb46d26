// tests/ops/torch_parity_test.cpp: the op-table rows against PyTorch. The fixture
// tests/data/ops/torch_golden.json (written by tests/ops/make_fixtures.py with Debian's
// python3-torch) holds, per row name, inputs, torch's output, an output gradient and
// torch's input gradients; each row runs on those inputs and must agree in double.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "ops/op_table.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Tensor;
using fec::Var;
using nlohmann::json;

constexpr double kRtol = 1e-9;
constexpr double kAtol = 1e-12;

const json& golden() {
  static const json doc = [] {
    std::ifstream in(std::string(FEC_TEST_DATA_DIR) + "/ops/torch_golden.json");
    if (!in) throw std::runtime_error("cannot open tests/data/ops/torch_golden.json");
    return json::parse(in);
  }();
  return doc;
}

Tensor<double> tensor_of(const json& e) {
  return Tensor<double>::from(e.at("shape").get<fec::Shape>(), e.at("values").get<std::vector<double>>());
}

::testing::AssertionResult close(const Tensor<double>& got, const Tensor<double>& want, const std::string& what) {
  if (got.shape() != want.shape())
    return ::testing::AssertionFailure() << what << ": shape " << fec::to_string(got.shape()) << " vs torch "
                                         << fec::to_string(want.shape());
  for (fec::index_t i = 0; i < got.numel(); ++i)
    if (!(std::abs(got[i] - want[i]) <= kAtol + kRtol * std::abs(want[i])))
      return ::testing::AssertionFailure() << what << " element " << i << ": " << got[i] << " vs torch "
                                           << want[i];
  return ::testing::AssertionSuccess();
}

TEST(TorchParity, FixtureIsThere) {
  ASSERT_NO_THROW(golden());
  EXPECT_GE(golden().at("cases").size(), 60u);
}

TEST(TorchParity, EveryFixtureRowMatchesTorch) {
  for (const auto& [name, c] : golden().at("cases").items()) {
    SCOPED_TRACE(name);
    const fec::testing::OpCase* row = fec::testing::find_op_case(name);
    ASSERT_NE(row, nullptr) << "fixture row " << name << " is not in op_table.hpp";
    const auto& inputs = c.at("inputs");
    ASSERT_EQ(inputs.size(), row->args.size());
    std::vector<Var<double>> xs;
    for (std::size_t i = 0; i < inputs.size(); ++i) {
      Tensor<double> x = tensor_of(inputs[i]);
      ASSERT_EQ(x.shape(), row->args[i].shape) << "input " << i << " shape differs from the table's";
      xs.push_back(fec::param(x));
    }
    const Var<double> y = row->fn(xs);
    EXPECT_TRUE(close(y.value(), tensor_of(c.at("output")), "output"));
    y.backward(tensor_of(c.at("grad_output")));
    for (std::size_t i = 0; i < xs.size(); ++i) {
      const json& g = c.at("grads")[i];
      if (g.is_null()) continue;  // torch does not differentiate this input
      ASSERT_TRUE(xs[i].grad().defined()) << "input " << i << " got no gradient";
      EXPECT_TRUE(close(xs[i].grad(), tensor_of(g), "grad of input " + std::to_string(i)));
    }
  }
}

}  // namespace FEC_TEST_UNIT
