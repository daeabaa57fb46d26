// fec/core/error.hpp: the error types and the always-on FEC_CHECK.
//
// Every failure in fec throws; nothing aborts or logs and carries on. A message names
// the call and shows what was expected and what came, e.g.
//   matmul(): inner dimensions differ: [2, 3] x [4, 5]
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace fec {

/// Base of every exception fec throws.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Tensor shapes that do not fit the call (rank, sizes, broadcasting).
class ShapeError : public Error {
 public:
  using Error::Error;
};

/// A value outside what the call accepts (negative size, NaN action, unknown name).
class ValueError : public Error {
 public:
  using Error::Error;
};

/// A file or stream that cannot be opened, read or written, or is cut short.
class IoError : public Error {
 public:
  using Error::Error;
};

/// Content that does not parse or validate (JSON, safetensors header, task spec).
class ParseError : public Error {
 public:
  using Error::Error;
};

namespace detail {

template <class... Args>
std::string concat_message(Args&&... args) {
  std::ostringstream os;
  (os << ... << std::forward<Args>(args));
  return os.str();
}

}  // namespace detail

/// Throws `ErrorType` with the streamed arguments as the message.
template <class ErrorType = Error, class... Args>
[[noreturn]] void fail(Args&&... args) {
  throw ErrorType(detail::concat_message(std::forward<Args>(args)...));
}

}  // namespace fec

/// Always-on check: FEC_CHECK(cond, ErrorType, "call(): what ", value, ...).
/// The message parts are only formatted when the check fails.
#define FEC_CHECK(cond, ErrorType, ...)                   \
  do {                                                    \
    if (!(cond)) [[unlikely]] {                           \
      ::fec::fail<ErrorType>(__VA_ARGS__);                \
    }                                                     \
  } while (false)
