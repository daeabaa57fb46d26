// fec/conditioning/future_condition.hpp: the four test-time future conditions of the paper's
// evaluation (Table I) and the deterministic choice of a wrong future.
//
//   NoFuture     no informative future (a static clip of the current frame, or a model
//                trained without futures; the result table says which)
//   GTFuture     the demonstration's own future frames (an oracle at test time)
//   GenFuture    the clip the pipeline generates (grounding -> twin rollout -> inpainting)
//   WrongFuture  a clip of a different task (test-time only)
#pragma once

#include <algorithm>
#include <array>
#include <string>
#include <string_view>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/random.hpp"

namespace fec::conditioning {

using fec::to_string;  // shapes; the overloads below add conditions and transforms

enum class FutureCondition { no_future, gt_future, gen_future, wrong_future };

inline constexpr std::array<FutureCondition, 4> all_future_conditions{
    FutureCondition::no_future, FutureCondition::gt_future, FutureCondition::gen_future, FutureCondition::wrong_future};

/// "NoFuture", "GTFuture", "GenFuture", "WrongFuture" (the paper's column names).
inline std::string_view to_string(FutureCondition c) {
  switch (c) {
    case FutureCondition::no_future: return "NoFuture";
    case FutureCondition::gt_future: return "GTFuture";
    case FutureCondition::gen_future: return "GenFuture";
    case FutureCondition::wrong_future: return "WrongFuture";
  }
  return "?";
}

/// Parses a condition name (case-sensitive, as to_string writes it); ValueError lists the valid ones.
inline FutureCondition parse_future_condition(std::string_view name) {
  for (FutureCondition c : all_future_conditions)
    if (to_string(c) == name) return c;
  fail<ValueError>("parse_future_condition(): unknown condition '", name,
                   "'; valid: NoFuture, GTFuture, GenFuture, WrongFuture");
}

/// Index into `tasks` of a task other than `current`, chosen uniformly by `seed` (the
/// same seed gives the same choice). ValueError when no other task exists.
inline std::size_t pick_wrong_future(const std::vector<std::string>& tasks, std::string_view current,
                                     std::uint64_t seed) {
  std::vector<std::size_t> others;
  for (std::size_t i = 0; i < tasks.size(); ++i)
    if (tasks[i] != current) others.push_back(i);
  FEC_CHECK(!others.empty(), ValueError, "pick_wrong_future(): no task other than '", current, "' among ",
            tasks.size(), " tasks");
  Generator gen(seed);
  return others[static_cast<std::size_t>(gen.integer(0, static_cast<std::int64_t>(others.size()) - 1))];
}

}  // namespace fec::conditioning
