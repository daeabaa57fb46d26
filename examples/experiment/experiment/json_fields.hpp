// experiment/json_fields.hpp: reading the fields of the experiment's JSON files (protocol.json,
// record lines) with their types checked first, so that a malformed file is a ParseError naming
// the field, never an out-of-range conversion (a float such as 5e86 read as an integer is
// undefined behaviour in nlohmann's get<>(); fuzz_experiment_state found it).
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"

namespace fec::experiment::detail {

template <class T>
struct is_vector : std::false_type {};
template <class E>
struct is_vector<std::vector<E>> : std::true_type {};

/// `v` into `out`, or a ParseError of `call` naming `key`.
template <class T>
void read_value(const char* call, const std::string& key, const nlohmann::json& v, T& out) {
  if constexpr (std::is_same_v<T, bool>) {
    FEC_CHECK(v.is_boolean(), ParseError, call, ": field '", key, "' must be true or false, got ", v.dump());
    out = v.get<bool>();
  } else if constexpr (std::is_integral_v<T>) {
    FEC_CHECK(v.is_number_integer(), ParseError, call, ": field '", key, "' must be an integer, got ", v.dump());
    if (v.is_number_unsigned()) {
      const auto u = v.get<std::uint64_t>();
      FEC_CHECK(u <= static_cast<std::uint64_t>(std::numeric_limits<T>::max()), ParseError, call, ": field '", key,
                "' is out of range: ", u);
      out = static_cast<T>(u);
    } else {
      const auto s = v.get<std::int64_t>();
      FEC_CHECK(s >= 0 || std::is_signed_v<T>, ParseError, call, ": field '", key, "' must be >= 0, got ", s);
      if constexpr (std::is_signed_v<T>)
        FEC_CHECK(s >= static_cast<std::int64_t>(std::numeric_limits<T>::min()) &&
                      s <= static_cast<std::int64_t>(std::numeric_limits<T>::max()),
                  ParseError, call, ": field '", key, "' is out of range: ", s);
      out = static_cast<T>(s);
    }
  } else if constexpr (std::is_floating_point_v<T>) {
    FEC_CHECK(v.is_number(), ParseError, call, ": field '", key, "' must be a number, got ", v.dump());
    out = v.get<T>();
  } else if constexpr (std::is_same_v<T, std::string>) {
    FEC_CHECK(v.is_string(), ParseError, call, ": field '", key, "' must be a string, got ", v.dump());
    out = v.get<std::string>();
  } else {
    static_assert(is_vector<T>::value, "read_value(): bool, integers, floating point, strings and vectors of them");
    FEC_CHECK(v.is_array(), ParseError, call, ": field '", key, "' must be an array, got ", v.dump());
    out.clear();
    for (std::size_t i = 0; i < v.size(); ++i) {
      typename T::value_type e{};
      read_value(call, key + "[" + std::to_string(i) + "]", v[i], e);
      out.push_back(std::move(e));
    }
  }
}

/// Field `key` of the object `j` into `out`, or a ParseError of `call` naming it.
template <class T>
void read_field(const char* call, const nlohmann::json& j, const char* key, T& out) {
  FEC_CHECK(j.is_object(), ParseError, call, ": expected a JSON object, got ", j.dump().substr(0, 200));
  const auto it = j.find(key);
  FEC_CHECK(it != j.end(), ParseError, call, ": missing field '", key, "'");
  read_value(call, key, *it, out);
}

}  // namespace fec::experiment::detail
