// tests/core/tensor_test.cpp: Tensor<T> factories, handle semantics, the views (reshape,
// select0, narrow0) sharing storage, clone independence, element access and its errors.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "fec/core/tensor.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Shape;
using fec::Tensor;
using fec::testing::throws_with;
using Vec = std::vector<float>;

TEST(Tensor, Factories) {
  EXPECT_EQ(Tensor<float>::zeros({2, 3}).to_vector(), Vec(6, 0.f));
  EXPECT_EQ(Tensor<float>::ones({4}).to_vector(), Vec(4, 1.f));
  EXPECT_EQ(Tensor<float>::full({2}, 2.5f).to_vector(), (Vec{2.5f, 2.5f}));
  const Tensor<double> s = Tensor<double>::scalar(7);
  EXPECT_EQ(s.dim(), 0);
  EXPECT_EQ(s.numel(), 1);
  EXPECT_EQ(s.item(), 7);
  EXPECT_EQ(Tensor<float>::arange(4).to_vector(), (Vec{0, 1, 2, 3}));
  const Tensor<float> t = Tensor<float>::from({2, 2}, {1, 2, 3, 4});
  EXPECT_EQ(t.shape(), (Shape{2, 2}));
  EXPECT_EQ(t.size(-1), 2);
  EXPECT_EQ(t.at({1, 0}), 3.f);
  const Tensor<float> e = Tensor<float>::empty({0, 5});
  EXPECT_EQ(e.numel(), 0);
  EXPECT_TRUE(e.defined());
  EXPECT_FALSE(Tensor<float>().defined());
}

TEST(Tensor, AtOnAnUndefinedTensorThrowsInsteadOfDereferencingNull) {
  const Tensor<float> t;
  EXPECT_THROW(t.at({}), fec::ValueError);
}

TEST(Tensor, FactoryErrors) {
  EXPECT_TRUE(throws_with<fec::ShapeError>([] { Tensor<float>::from({2, 3}, {1, 2}); },
                                           {"Tensor::from()", "[2, 3]", "6", "2 values"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { Tensor<float>::zeros({2, -1}); }, {"negative", "[2, -1]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { Tensor<float>::arange(-1); }, {"arange()", "-1"}));
}

TEST(Tensor, CopyIsAHandleCloneIsIndependent) {
  Tensor<float> a = Tensor<float>::from({3}, {1, 2, 3});
  Tensor<float> b = a;  // shares storage
  Tensor<float> c = a.clone();
  b[0] = 10;
  EXPECT_EQ(a[0], 10);
  EXPECT_TRUE(a.shares_storage_with(b));
  EXPECT_FALSE(a.shares_storage_with(c));
  c[1] = -5;
  EXPECT_EQ(a[1], 2);
  EXPECT_EQ(c.to_vector(), (Vec{1, -5, 3}));
  EXPECT_FALSE(a.is_sole_owner());
  EXPECT_TRUE(c.is_sole_owner());
}

TEST(Tensor, ReshapeIsAViewWithInference) {
  Tensor<float> a = Tensor<float>::from({2, 3}, {0, 1, 2, 3, 4, 5});
  Tensor<float> r = a.reshape({3, -1});
  EXPECT_EQ(r.shape(), (Shape{3, 2}));
  EXPECT_TRUE(r.shares_storage_with(a));
  r.at({2, 1}) = 50;  // writes through
  EXPECT_EQ(a.at({1, 2}), 50);
  EXPECT_EQ(a.reshape({-1}).shape(), Shape{6});
  EXPECT_EQ(a.reshape({1, -1, 1}).shape(), (Shape{1, 6, 1}));
  EXPECT_EQ(a.flatten().shape(), Shape{6});
  EXPECT_EQ(Tensor<float>::scalar(1).reshape({1, 1}).shape(), (Shape{1, 1}));
  EXPECT_EQ(Tensor<float>::zeros({0, 4}).reshape({-1, 2}).shape(), (Shape{0, 2}));
}

TEST(Tensor, ReshapeErrorsNameBothShapes) {
  const Tensor<float> a = Tensor<float>::zeros({2, 3});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.reshape({4, -1}); }, {"reshape()", "[2, 3]", "[4, -1]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.reshape({-1, -1}); }, {"reshape()", "more than one -1"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.reshape({7}); }, {"reshape()", "[2, 3]", "6 elements", "[7]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.reshape({-2, 3}); }, {"reshape()", "invalid size"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { Tensor<float>().reshape({1}); }, {"reshape()", "undefined"}));
  EXPECT_EQ(a.shape(), (Shape{2, 3}));  // unchanged by the failed calls
}

TEST(Tensor, Select0AndNarrow0AreViews) {
  Tensor<float> a = Tensor<float>::from({3, 2}, {0, 1, 2, 3, 4, 5});
  Tensor<float> row = a.select0(1);
  EXPECT_EQ(row.shape(), Shape{2});
  EXPECT_EQ(row.to_vector(), (Vec{2, 3}));
  row[1] = 30;
  EXPECT_EQ(a.at({1, 1}), 30);
  Tensor<float> rows = a.narrow0(1, 2);
  EXPECT_EQ(rows.shape(), (Shape{2, 2}));
  EXPECT_EQ(rows.to_vector(), (Vec{2, 30, 4, 5}));
  EXPECT_TRUE(rows.shares_storage_with(a));
  EXPECT_FALSE(rows.is_sole_owner());
  // Views of views, and reshape of a view, keep the offset.
  Tensor<float> last = rows.select0(1);
  EXPECT_EQ(last.to_vector(), (Vec{4, 5}));
  EXPECT_EQ(rows.reshape({4}).to_vector(), (Vec{2, 30, 4, 5}));
  rows.fill_(-1);
  EXPECT_EQ(a.to_vector(), (Vec{0, 1, -1, -1, -1, -1}));
  EXPECT_EQ(a.narrow0(3, 0).numel(), 0);
  const Tensor<float> cl = rows.clone();  // a clone of a view owns only the view's elements
  EXPECT_TRUE(cl.is_sole_owner());
  EXPECT_EQ(cl.to_vector(), (Vec{-1, -1, -1, -1}));
}

TEST(Tensor, ViewErrors) {
  const Tensor<float> a = Tensor<float>::zeros({3, 2});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.select0(3); }, {"select0()", "3", "[3, 2]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.select0(-1); }, {"select0()", "-1"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { Tensor<float>::scalar(1).select0(0); }, {"select0()", "scalar"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.narrow0(2, 2); }, {"narrow0()", "[2, 4)", "[3, 2]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.narrow0(-1, 1); }, {"narrow0()"}));
}

TEST(Tensor, AtChecksRankAndBounds) {
  Tensor<float> a = Tensor<float>::zeros({2, 3});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.at({0}); }, {"at()", "1 indices", "rank-2", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.at({1, 3}); }, {"at()", "index 3", "dim 1", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.at({-1, 0}); }, {"at()", "index -1", "dim 0"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.item(); }, {"item()", "[2, 3]"}));
  a.at({1, 2}) = 4;
  EXPECT_EQ(a[5], 4);
  EXPECT_EQ(Tensor<float>::scalar(3).at({}), 3);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.size(2); }, {"size()", "2"}));
}

TEST(Tensor, CopyFillConvertCompare) {
  Tensor<float> a = Tensor<float>::zeros({2, 2});
  a.copy_(Tensor<float>::from({2, 2}, {1, 2, 3, 4}));
  EXPECT_EQ(a.to_vector(), (Vec{1, 2, 3, 4}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a.copy_(Tensor<float>::zeros({4})); }, {"copy_()", "[4]", "[2, 2]"}));
  EXPECT_EQ(a.to_vector(), (Vec{1, 2, 3, 4}));
  const Tensor<double> d = a.to<double>();
  EXPECT_EQ(d.to_vector(), (std::vector<double>{1, 2, 3, 4}));
  EXPECT_EQ(Tensor<double>::from({1}, {0.1}).to<float>()[0], 0.1f);
  EXPECT_TRUE(fec::bitwise_equal(a, a.clone()));
  EXPECT_FALSE(fec::bitwise_equal(a, a.reshape({4})));  // same bytes, different shape
  EXPECT_FALSE(fec::bitwise_equal(Tensor<float>::scalar(0.f), Tensor<float>::scalar(-0.f)));
  const float nan = std::nanf("");
  EXPECT_TRUE(fec::bitwise_equal(Tensor<float>::scalar(nan), Tensor<float>::scalar(nan)));
  // Regression: converting an undefined tensor gave a defined scalar of garbage.
  EXPECT_FALSE(Tensor<float>().to<double>().defined());
  a.zero_();
  EXPECT_EQ(a.to_vector(), Vec(4, 0.f));
  std::ostringstream os;
  os << Tensor<float>::from({2}, {1.5f, 2}) << ' ' << Tensor<float>();
  EXPECT_EQ(os.str(), "Tensor(shape=[2], values=[1.5, 2]) Tensor(undefined)");
}

}  // namespace FEC_TEST_UNIT
