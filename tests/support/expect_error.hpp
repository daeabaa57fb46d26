// tests/support/expect_error.hpp: asserting that a call throws a given fec error type and
// that its message names what it should (the call, the shapes or values involved).
#pragma once

#include <gtest/gtest.h>

#include <exception>
#include <initializer_list>
#include <string>
#include <string_view>
#include <utility>

namespace fec::testing {

/// Success when f() throws an E (or a subclass) whose what() contains every part.
template <class E, class F>
::testing::AssertionResult throws_with(F&& f, std::initializer_list<std::string_view> parts) {
  try {
    f();
  } catch (const E& e) {
    const std::string msg = e.what();
    for (std::string_view p : parts)
      if (msg.find(p) == std::string::npos)
        return ::testing::AssertionFailure() << "message \"" << msg << "\" lacks \"" << p << "\"";
    return ::testing::AssertionSuccess();
  } catch (const std::exception& e) {
    return ::testing::AssertionFailure() << "threw a different type: " << e.what();
  } catch (...) {
    return ::testing::AssertionFailure() << "threw a non-std exception";
  }
  return ::testing::AssertionFailure() << "did not throw";
}

/// Expects f() to throw an E (or a subclass) whose message contains `needle`.
template <class E, class F>
void expect_error(F&& f, const std::string& needle) {
  EXPECT_TRUE(throws_with<E>(std::forward<F>(f), {needle}));
}

}  // namespace fec::testing
