// fec/grounding/detail/json_access.hpp: typed, path-naming access to JSON fields.
//
// Every reader in fec::grounding (ontology, scene state, task spec) goes through these so a
// bad document always gives a ParseError that names the field, e.g.
//   Ontology::from_json(): field 'tasks.open_drawer.object' must be a string, got 3
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"

namespace fec::grounding::detail {

using json = nlohmann::json;

/// `parent.key` (or `key` at the root) for error messages.
inline std::string join_path(std::string_view parent, std::string_view key) {
  if (parent.empty()) return std::string(key);
  std::string out(parent);
  out += '.';
  out += key;
  return out;
}

/// JSON text of a value; invalid UTF-8 in strings is replaced rather than thrown on.
inline std::string safe_dump(const json& v) { return v.dump(-1, ' ', false, json::error_handler_t::replace); }

/// A short, single-line rendering of a JSON value for error messages.
inline std::string preview(const json& v) {
  std::string s = v.dump(-1, ' ', true, json::error_handler_t::replace);
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

inline const json& require(std::string_view call, const json& obj, std::string_view key,
                           std::string_view parent) {
  FEC_CHECK(obj.is_object(), ParseError, call, ": field '", parent, "' must be an object, got ",
            preview(obj));
  auto it = obj.find(std::string(key));
  FEC_CHECK(it != obj.end(), ParseError, call, ": missing field '", join_path(parent, key), "'");
  return *it;
}

inline const json& require_object(std::string_view call, const json& v, std::string_view path) {
  FEC_CHECK(v.is_object(), ParseError, call, ": field '", path, "' must be an object, got ",
            preview(v));
  return v;
}

inline std::string as_string(std::string_view call, const json& v, std::string_view path) {
  FEC_CHECK(v.is_string(), ParseError, call, ": field '", path, "' must be a string, got ",
            preview(v));
  return v.get<std::string>();
}

inline double as_number(std::string_view call, const json& v, std::string_view path) {
  FEC_CHECK(v.is_number(), ParseError, call, ": field '", path, "' must be a number, got ",
            preview(v));
  const double x = v.get<double>();
  FEC_CHECK(std::isfinite(x), ParseError, call, ": field '", path, "' must be finite, got ",
            preview(v));
  return x;
}

inline bool as_bool(std::string_view call, const json& v, std::string_view path) {
  FEC_CHECK(v.is_boolean(), ParseError, call, ": field '", path, "' must be true or false, got ",
            preview(v));
  return v.get<bool>();
}

inline std::array<double, 3> as_vec3(std::string_view call, const json& v, std::string_view path) {
  FEC_CHECK(v.is_array() && v.size() == 3, ParseError, call, ": field '", path,
            "' must be an array of 3 numbers, got ", preview(v));
  std::array<double, 3> out{};
  for (std::size_t i = 0; i < 3; ++i) out[i] = as_number(call, v[i], join_path(path, std::to_string(i)));
  return out;
}

inline std::vector<std::string> as_strings(std::string_view call, const json& v,
                                           std::string_view path) {
  FEC_CHECK(v.is_array(), ParseError, call, ": field '", path,
            "' must be an array of strings, got ", preview(v));
  std::vector<std::string> out;
  out.reserve(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out.push_back(as_string(call, v[i], join_path(path, std::to_string(i))));
  return out;
}

/// Optional string field: `fallback` when absent.
inline std::string opt_string(std::string_view call, const json& obj, std::string_view key,
                              std::string_view parent, std::string fallback = {}) {
  auto it = obj.find(std::string(key));
  if (it == obj.end() || it->is_null()) return fallback;
  return as_string(call, *it, join_path(parent, key));
}

inline std::vector<std::string> opt_strings(std::string_view call, const json& obj,
                                            std::string_view key, std::string_view parent) {
  auto it = obj.find(std::string(key));
  if (it == obj.end() || it->is_null()) return {};
  return as_strings(call, *it, join_path(parent, key));
}

/// Largest nesting depth of a JSON text, counted without parsing it, so a hostile document
/// (a million nested brackets) is refused before the parser sees it.
inline std::size_t nesting_depth(std::string_view text) {
  std::size_t depth = 0, max_depth = 0;
  bool in_string = false, escaped = false;
  for (char c : text) {
    if (in_string) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') in_string = false;
      continue;
    }
    if (c == '"') in_string = true;
    else if (c == '{' || c == '[') max_depth = std::max(max_depth, ++depth);
    else if ((c == '}' || c == ']') && depth > 0) --depth;
  }
  return max_depth;
}

/// Parses a JSON text, refusing more than `max_depth` levels; ParseError names `what`.
inline json parse_bounded(std::string_view call, std::string_view text, std::string_view what,
                          std::size_t max_depth = 32) {
  const std::size_t depth = nesting_depth(text);
  FEC_CHECK(depth <= max_depth, ParseError, call, ": ", what, " nests ", depth,
            " levels deep, at most ", max_depth, " accepted");
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  FEC_CHECK(!j.is_discarded(), ParseError, call, ": ", what, " is not valid JSON: ",
            preview(json(std::string(text.substr(0, 60)))));
  return j;
}

}  // namespace fec::grounding::detail
