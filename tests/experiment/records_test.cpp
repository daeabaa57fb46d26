// tests/experiment/records_test.cpp: the experiment's tables are recomputed from its records
// (mean and sample std over seeds, the paper's block layout), the store resumes and merges, and
// the protocol refuses bad values and round-trips through its fingerprint.
#include <gtest/gtest.h>

#include <filesystem>

#include "experiment/protocol.hpp"
#include "experiment/records.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

namespace ex = fec::experiment;
namespace fs = std::filesystem;
using fec::testing::throws_with;

ex::EpisodeRecord rec(const std::string& ctrl, const std::string& task, const std::string& cond, std::uint64_t seed,
                      std::uint64_t episode, bool success, const std::string& bench = "CALVIN") {
  ex::EpisodeRecord r;
  r.controller = ctrl, r.benchmark = bench, r.task = task, r.condition = cond, r.seed = seed, r.episode = episode;
  r.success = success, r.steps = 10;
  return r;
}

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("fec_experiment_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

TEST(ExperimentTables, MeanAndSampleStdOverSeeds) {
  // Seed 1: 1 of 2 episodes (50%); seed 2: 2 of 2 (100%); seed 3: 0 of 2 (0%).
  std::vector<ex::EpisodeRecord> r;
  for (int e = 0; e < 2; ++e) {
    r.push_back(rec("BC", "open_drawer", "GTFuture", 1, e, e == 0));
    r.push_back(rec("BC", "open_drawer", "GTFuture", 2, e, true));
    r.push_back(rec("BC", "open_drawer", "GTFuture", 3, e, false));
    r.push_back(rec("BC", "close_drawer", "GTFuture", 1, e, true));
    r.push_back(rec("BC", "close_drawer", "GTFuture", 2, e, true));
    r.push_back(rec("BC", "close_drawer", "GTFuture", 3, e, true));
  }
  const auto t = ex::success_table(r, {"open_drawer", "close_drawer"});
  const ex::Cell* c = t.cell("BC", "CALVIN", "open_drawer", "GTFuture");
  ASSERT_NE(c, nullptr);
  EXPECT_DOUBLE_EQ(c->stat.mean, 50.0);
  EXPECT_DOUBLE_EQ(c->stat.std, 50.0);  // sqrt(((0)^2 + 50^2 + 50^2) / 2)
  EXPECT_EQ(c->stat.n, 3);
  EXPECT_EQ(c->episodes, 6);
  // The average row: per seed the mean over tasks (75, 100, 50), then over seeds.
  const ex::Cell* a = t.cell("BC", "CALVIN", "average", "GTFuture");
  ASSERT_NE(a, nullptr);
  EXPECT_DOUBLE_EQ(a->stat.mean, 75.0);
  EXPECT_DOUBLE_EQ(a->stat.std, 25.0);
  EXPECT_EQ(t.cell("BC", "CALVIN", "open_drawer", "NoFuture"), nullptr);
  const std::string md = ex::success_markdown(t);
  EXPECT_NE(md.find("### BC on CALVIN"), std::string::npos) << md;
  EXPECT_NE(md.find("| open_drawer | - | 50.0 ± 50.0 | - | - |"), std::string::npos) << md;
  EXPECT_NE(md.find("| **average** | - | 75.0 ± 25.0 |"), std::string::npos) << md;
  // Rows follow the given task order, not the records' order.
  EXPECT_LT(md.find("open_drawer"), md.find("close_drawer"));
  const std::string csv = ex::success_csv(t);
  EXPECT_NE(csv.find("BC,CALVIN,open_drawer,GTFuture,50.0000,50.0000,3,6"), std::string::npos) << csv;
}

TEST(ExperimentTables, BlocksPerControllerAndBenchmarkRobustnessLeftOut) {
  std::vector<ex::EpisodeRecord> r{rec("BC+RL", "open_drawer", "GenFuture", 42, 0, true),
                                   rec("SFP", "OpenSingleDoor", "WrongFuture", 42, 0, false, "RoboCasa")};
  ex::EpisodeRecord shifted = rec("BC", "open_drawer", "GTFuture", 42, 0, true);
  shifted.transform = "shift(+2)";
  r.push_back(shifted);
  const auto t = ex::success_table(r, {"open_drawer", "OpenSingleDoor"});
  EXPECT_NE(t.cell("BC+RL", "CALVIN", "open_drawer", "GenFuture"), nullptr);
  EXPECT_NE(t.cell("SFP", "RoboCasa", "OpenSingleDoor", "WrongFuture"), nullptr);
  EXPECT_EQ(t.cell("BC", "CALVIN", "open_drawer", "GTFuture"), nullptr);  // a robustness record
  const std::string md = ex::success_markdown(t);
  EXPECT_NE(md.find("### BC+RL on CALVIN"), std::string::npos);
  EXPECT_NE(md.find("### SFP on RoboCasa"), std::string::npos);
  EXPECT_EQ(md.find("### BC on"), std::string::npos);
  // One seed: no spread to show.
  EXPECT_NE(md.find("| open_drawer | - | - | 100.0 | - |"), std::string::npos) << md;

  const auto rob = ex::robustness_table(r, "BC", {"shift(-2)", "shift(+2)"});
  ASSERT_EQ(rob.transforms, std::vector<std::string>{"shift(+2)"});
  EXPECT_NE(ex::robustness_markdown(rob).find("| shift(+2) | 100.0 |"), std::string::npos) << ex::robustness_markdown(rob);
}

TEST(ExperimentTables, LearningCurvesAverageTasksThenSeeds) {
  std::vector<ex::CurvePoint> p;
  // Two tasks, two seeds, one condition: at step 100 task rates (0.5, 1.0) for seed 1, (0, 0.5) for seed 2.
  p.push_back({"CALVIN", "a", "GTFuture", 1, 100, 0.5});
  p.push_back({"CALVIN", "b", "GTFuture", 1, 100, 1.0});
  p.push_back({"CALVIN", "a", "GTFuture", 2, 100, 0.0});
  p.push_back({"CALVIN", "b", "GTFuture", 2, 100, 0.5});
  p.push_back({"RoboCasa", "c", "GTFuture", 1, 100, 0.0});  // another benchmark: not in CALVIN's curve
  const auto c = ex::learning_curves(p, "CALVIN");
  const ex::Cell& cell = c.by_condition.at("GTFuture").at(100);
  EXPECT_DOUBLE_EQ(cell.stat.mean, 50.0);  // seeds 75 and 25
  EXPECT_NEAR(cell.stat.std, 35.3553390593, 1e-9);
  EXPECT_NE(ex::curves_csv(c).find("GTFuture,100,50.0000,35.3553,2"), std::string::npos) << ex::curves_csv(c);
}

TEST(ExperimentStore, UnitsResumeAndRecordsRoundTripAndMerge) {
  const fs::path a = temp_dir("a"), b = temp_dir("b"), m = temp_dir("m");
  {
    ex::Store s(a);
    EXPECT_FALSE(s.done("eval/BC/42/open_drawer"));
    s.write_records("eval/BC/42/open_drawer", std::vector<ex::EpisodeRecord>{rec("BC", "open_drawer", "GTFuture", 42, 7, true)});
    s.finish("eval/BC/42/open_drawer", {{"episodes", 1}});
    EXPECT_TRUE(s.done("eval/BC/42/open_drawer"));
    EXPECT_EQ(s.info("eval/BC/42/open_drawer")->at("episodes"), 1);
  }
  {
    ex::Store s(b);
    s.write_records("eval/SFP/42/open_drawer", std::vector<ex::EpisodeRecord>{rec("SFP", "open_drawer", "NoFuture", 42, 7, false)});
    s.finish("eval/SFP/42/open_drawer", {});
  }
  ex::Store again(a);  // a new process on the same folder sees the finished unit
  EXPECT_TRUE(again.done("eval/BC/42/open_drawer"));
  const auto back = again.read_records<ex::EpisodeRecord>("eval");
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].to_json(), rec("BC", "open_drawer", "GTFuture", 42, 7, true).to_json());

  ex::Store merged(m);
  merged.merge_from(a);
  merged.merge_from(b);
  EXPECT_TRUE(merged.done("eval/BC/42/open_drawer"));
  EXPECT_TRUE(merged.done("eval/SFP/42/open_drawer"));
  const auto all = merged.read_records<ex::EpisodeRecord>("eval");
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].controller, "BC");  // files in name order: BC before SFP
  EXPECT_EQ(all[1].controller, "SFP");
  EXPECT_TRUE(throws_with<fec::IoError>([&] { merged.merge_from(m / "none"); }, {"merge_from", "none"}));
  for (const auto& d : {a, b, m}) fs::remove_all(d);
}

TEST(ExperimentStore, BadRecordLineNamesTheFileAndLine) {
  const fs::path d = temp_dir("bad");
  ex::write_text(d / "records" / "eval" / "x.jsonl", "{\"controller\":\"BC\"}\nnot json\n");
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::read_jsonl(d / "records" / "eval" / "x.jsonl"); }, {"x.jsonl", "line 2"}));
  // A line that is JSON but not a record names the record type and the missing field.
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::EpisodeRecord::from_json({{"controller", "BC"}}); },
                                           {"EpisodeRecord::from_json()", "benchmark"}));
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::CurvePoint::from_json(nlohmann::json::array()); },
                                           {"CurvePoint::from_json()"}));
  // A huge float where an integer belongs (found by fuzz_experiment_state: the conversion was
  // undefined behaviour) and a negative seed are refused, naming the field.
  nlohmann::json line = rec("BC", "open_drawer", "GTFuture", 42, 7, true).to_json();
  line["seed"] = 5.01e86;
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::EpisodeRecord::from_json(line); }, {"'seed'", "integer"}));
  line["seed"] = -3;
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::EpisodeRecord::from_json(line); }, {"'seed'", ">= 0", "-3"}));
  line["seed"] = 42;
  line["steps"] = 1e10;
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::EpisodeRecord::from_json(line); }, {"'steps'"}));
  line["steps"] = std::int64_t{1} << 40;  // an integer, but not an int
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::EpisodeRecord::from_json(line); }, {"'steps'", "out of range"}));
  fs::remove_all(d);
}

TEST(ExperimentProtocol, FingerprintRoundTripsAndBadValuesAreNamed) {
  const ex::Protocol p = ex::paper_protocol();
  EXPECT_EQ(p.seeds, (std::vector<std::uint64_t>{42, 43, 44}));
  EXPECT_EQ(p.rl_steps, 140000);
  EXPECT_EQ(p.eval_episodes, 300);
  EXPECT_EQ(p.max_steps, 200);
  EXPECT_EQ(p.sample_steps, 20);
  EXPECT_EQ(p.tasks.size(), 10u);
  EXPECT_EQ(ex::Protocol::from_json(p.to_json()).to_json(), p.to_json());
  const ex::Protocol s = ex::smoke_protocol();
  EXPECT_EQ(s.tasks, p.tasks);  // every task in the smoke run too
  EXPECT_EQ(s.seeds.size(), 1u);

  nlohmann::json j = p.to_json();
  j.erase("rl_steps");
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::Protocol::from_json(j); }, {"rl_steps"}));
  j = p.to_json();
  j["demos"] = "many";
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::Protocol::from_json(j); }, {"demos"}));
  j = p.to_json();
  j["shifts"] = {0, 2.5};
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { ex::Protocol::from_json(j); }, {"shifts[1]", "integer"}));
  ex::Protocol bad = p;
  bad.windows = {7};
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { bad.validate(); }, {"window", "7"}));
  bad = p;
  bad.nofuture = "zero";
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { bad.validate(); }, {"nofuture", "zero"}));
  bad = p;
  bad.gen_twin = "oracle";
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { bad.validate(); }, {"gen_twin", "oracle"}));
  bad = p;
  bad.rl_buffer = 10;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { bad.validate(); }, {"rl_buffer 10", "rl_batch 256"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { ex::preset_protocol("huge"); }, {"huge"}));
}

TEST(ExperimentProtocol, ShardsSplitTheGridAndEstimateGrowsWithTheBudget) {
  const ex::Shard s = ex::parse_shard("1/3");
  EXPECT_EQ(s.index, 1);
  EXPECT_EQ(s.count, 3);
  int owned = 0;
  for (std::size_t k = 0; k < 9; ++k) owned += s.owns(k);
  EXPECT_EQ(owned, 3);
  EXPECT_TRUE(s.owns(4));
  EXPECT_FALSE(s.owns(3));
  for (const char* bad : {"3/3", "1", "-1/2", "1/0", "1/2x"})
    EXPECT_TRUE(throws_with<fec::ValueError>([&] { ex::parse_shard(bad); }, {bad})) << bad;
  const auto smoke = ex::estimate(ex::smoke_protocol()), paper = ex::estimate(ex::paper_protocol());
  EXPECT_GT(smoke.seconds, 0);
  EXPECT_GT(paper.seconds, 100 * smoke.seconds);
  EXPECT_TRUE(paper.phases.contains("bc_rl"));
}

}  // namespace FEC_TEST_UNIT
