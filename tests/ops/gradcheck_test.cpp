// tests/ops/gradcheck_test.cpp: every row of the op table (op_table.hpp) passes the shared
// finite-difference gradient check in double, and the table covers every op issue 2 lists.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <set>

#include "ops/op_table.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::testing::OpCase;
using fec::testing::op_cases;

class OpGradCheck : public ::testing::TestWithParam<OpCase> {};

TEST_P(OpGradCheck, MatchesCentralDifferences) {
  const OpCase& c = GetParam();
  EXPECT_TRUE(fec::testing::gradcheck(c.fn, fec::testing::sample_inputs(c), c.options)) << c.name;
}

INSTANTIATE_TEST_SUITE_P(OpTable, OpGradCheck, ::testing::ValuesIn(op_cases()),
                         [](const ::testing::TestParamInfo<OpCase>& info) { return info.param.name; });

TEST(OpTable, CoversEveryRequiredOp) {
  std::set<std::string> covered;
  for (const auto& c : op_cases()) covered.insert(c.op);
  for (const auto& op : fec::testing::required_ops()) EXPECT_TRUE(covered.count(op)) << "no op-table row for " << op;
}

TEST(OpTable, NamesAreUniqueAndValidParameterNames) {
  std::set<std::string> names;
  for (const auto& c : op_cases()) {
    EXPECT_TRUE(names.insert(c.name).second) << "duplicate row " << c.name;
    EXPECT_FALSE(c.name.empty());
    EXPECT_TRUE(std::all_of(c.name.begin(), c.name.end(),
                            [](unsigned char ch) { return std::isalnum(ch) || ch == '_'; }))
        << c.name;
  }
}

// The checker itself must be able to fail: a rule with a wrong factor is caught.
TEST(OpTable, GradcheckRejectsAWrongBackwardRule) {
  auto wrong_square = [](const std::vector<fec::Var<double>>& x) {
    return fec::autograd::record(fec::kernels::map(x[0].value(), [](double v) { return v * v; }), "bad_square",
                                 {&x[0]}, [](fec::autograd::Node<double>& n) {
                                   fec::ops::detail::send(
                                       n, 0, fec::kernels::zip(n.grad, n.input_value(0),
                                                               [](double g, double v) { return 3 * g * v; }, "t"));
                                 });
  };
  fec::Generator g(5);
  EXPECT_FALSE(fec::testing::gradcheck(wrong_square, {fec::randn<double>({3}, g)}));
}

}  // namespace FEC_TEST_UNIT
