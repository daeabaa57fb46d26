// fec/grounding/detail/json_schema.hpp: a validator for the subset of JSON Schema that the
// grounding schemas use (and that OpenAI-style structured output accepts): type (one or a
// list), enum, properties, required, additionalProperties (bool or schema), items,
// minItems, maxItems, minimum, maximum, minLength, maxLength. The same schema document is
// sent to the model and checked here, so the two never drift apart.
#pragma once

#include <cmath>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"
#include "fec/grounding/detail/json_access.hpp"

namespace fec::grounding::detail {

inline bool has_type(const nlohmann::json& v, std::string_view t) {
  if (t == "object") return v.is_object();
  if (t == "array") return v.is_array();
  if (t == "string") return v.is_string();
  if (t == "boolean") return v.is_boolean();
  if (t == "null") return v.is_null();
  if (t == "number") return v.is_number() && std::isfinite(v.get<double>());
  if (t == "integer") {
    if (v.is_number_integer()) return true;
    if (!v.is_number_float()) return false;
    const double x = v.get<double>();
    return std::isfinite(x) && x == std::floor(x);
  }
  return false;
}

/// Throws ParseError "<call>: field '<path>' ..." at the first violation.
inline void validate_schema(std::string_view call, const nlohmann::json& schema,
                            const nlohmann::json& v, const std::string& path) {
  const std::string where = path.empty() ? "<root>" : path;
  if (auto t = schema.find("type"); t != schema.end()) {
    bool ok = false;
    std::string names;
    if (t->is_string()) {
      ok = has_type(v, t->get<std::string>());
      names = t->get<std::string>();
    } else {
      for (const auto& x : *t) {
        ok = ok || has_type(v, x.get<std::string>());
        names += (names.empty() ? "" : " or ") + x.get<std::string>();
      }
    }
    FEC_CHECK(ok, ParseError, call, ": field '", where, "' must be of type ", names, ", got ",
              preview(v));
  }
  if (auto e = schema.find("enum"); e != schema.end()) {
    bool ok = false;
    for (const auto& x : *e) ok = ok || x == v;
    FEC_CHECK(ok, ParseError, call, ": field '", where, "' must be one of ", e->dump(), ", got ",
              preview(v));
  }
  if (v.is_number()) {
    const double x = v.get<double>();
    if (auto m = schema.find("minimum"); m != schema.end())
      FEC_CHECK(x >= m->get<double>(), ParseError, call, ": field '", where, "' must be >= ",
                m->get<double>(), ", got ", preview(v));
    if (auto m = schema.find("maximum"); m != schema.end())
      FEC_CHECK(x <= m->get<double>(), ParseError, call, ": field '", where, "' must be <= ",
                m->get<double>(), ", got ", preview(v));
  }
  if (v.is_string()) {
    const auto n = v.get_ref<const std::string&>().size();
    if (auto m = schema.find("minLength"); m != schema.end())
      FEC_CHECK(n >= m->get<std::size_t>(), ParseError, call, ": field '", where,
                "' must have at least ", m->get<std::size_t>(), " characters, got ", n);
    if (auto m = schema.find("maxLength"); m != schema.end())
      FEC_CHECK(n <= m->get<std::size_t>(), ParseError, call, ": field '", where,
                "' must have at most ", m->get<std::size_t>(), " characters, got ", n);
  }
  if (v.is_array()) {
    if (auto m = schema.find("minItems"); m != schema.end())
      FEC_CHECK(v.size() >= m->get<std::size_t>(), ParseError, call, ": field '", where,
                "' must have at least ", m->get<std::size_t>(), " items, got ", v.size());
    if (auto m = schema.find("maxItems"); m != schema.end())
      FEC_CHECK(v.size() <= m->get<std::size_t>(), ParseError, call, ": field '", where,
                "' must have at most ", m->get<std::size_t>(), " items, got ", v.size());
    if (auto it = schema.find("items"); it != schema.end())
      for (std::size_t i = 0; i < v.size(); ++i)
        validate_schema(call, *it, v[i], join_path(path, std::to_string(i)));
  }
  if (v.is_object()) {
    // Fields that are present are checked before missing ones are reported: a wrong type is
    // the more useful message.
    const auto props = schema.find("properties");
    const auto extra = schema.find("additionalProperties");
    for (const auto& [k, x] : v.items()) {
      if (props != schema.end() && props->contains(k)) {
        validate_schema(call, (*props)[k], x, join_path(path, k));
      } else if (extra != schema.end()) {
        if (extra->is_boolean())
          FEC_CHECK(extra->get<bool>(), ParseError, call, ": field '", join_path(path, k),
                    "' is not part of the schema");
        else
          validate_schema(call, *extra, x, join_path(path, k));
      }
    }
    if (auto r = schema.find("required"); r != schema.end())
      for (const auto& k : *r)
        FEC_CHECK(v.contains(k.get<std::string>()), ParseError, call, ": missing field '",
                  join_path(path, k.get<std::string>()), "'");
  }
}

}  // namespace fec::grounding::detail
