#include <gtest/gtest.h>

#include <set>

#include "fec/conditioning/future_condition.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using namespace fec::conditioning;

TEST(FutureCondition, NamesRoundTripAndUnknownNamesListTheValidOnes) {
  for (FutureCondition c : all_future_conditions) EXPECT_EQ(parse_future_condition(to_string(c)), c);
  EXPECT_EQ(to_string(FutureCondition::gt_future), "GTFuture");
  try {
    parse_future_condition("GoodFuture");
    FAIL();
  } catch (const fec::ValueError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("GoodFuture"), std::string::npos);
    EXPECT_NE(m.find("NoFuture, GTFuture, GenFuture, WrongFuture"), std::string::npos);
  }
}

TEST(WrongFuture, NeverTheSameTaskDeterministicBySeedAndCoversTheOthers) {
  const std::vector<std::string> tasks{"open_drawer", "close_drawer", "turn_on_led", "turn_off_led", "move_slider_left"};
  std::set<std::size_t> seen;
  for (std::uint64_t seed = 0; seed < 200; ++seed) {
    const std::size_t i = pick_wrong_future(tasks, "turn_on_led", seed);
    EXPECT_NE(tasks[i], "turn_on_led");
    EXPECT_EQ(i, pick_wrong_future(tasks, "turn_on_led", seed));  // same seed, same pick
    seen.insert(i);
  }
  EXPECT_EQ(seen.size(), tasks.size() - 1);  // every other task gets picked for some seed
  EXPECT_THROW(pick_wrong_future({"open_drawer"}, "open_drawer", 1), fec::ValueError);
  EXPECT_THROW(pick_wrong_future({}, "open_drawer", 1), fec::ValueError);
}

}  // namespace FEC_TEST_UNIT
