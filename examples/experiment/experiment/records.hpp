// experiment/records.hpp: what fec-experiment measures, as records it can recompute every
// table from, and the store that makes a run resumable and shardable.
//
// Every evaluation episode is one EpisodeRecord (a JSON line); every BC+RL evaluation during
// fine-tuning one CurvePoint. A run is cut into named work units ("eval/bc/42/open_drawer");
// a finished unit's records are written atomically to records/<unit>.jsonl and its marker to
// units/<unit>.json, so a killed run never leaves a half-written record file, and a rerun skips
// the units that have their marker. Shards (--shard i/n) write disjoint units into their own
// folders; `merge` copies the record files of several folders into one and the tables are
// recomputed from them.
#pragma once

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "experiment/json_fields.hpp"
#include "fec/core/error.hpp"
#include "fec/io/atomic_file.hpp"

namespace fec::experiment {


/// One closed-loop evaluation episode.
struct EpisodeRecord {
  std::string controller;   ///< "BC", "BC+RL" or "SFP"
  std::string benchmark;    ///< "CALVIN" or "RoboCasa"
  std::string task;
  std::string condition;    ///< "NoFuture", "GTFuture", "GenFuture", "WrongFuture"
  std::string transform = "identity";  ///< the temporal perturbation (robustness records)
  std::uint64_t seed = 0;   ///< training seed
  std::uint64_t episode = 0;  ///< the episode's environment seed
  bool success = false, invalid = false;
  int steps = 0;

  nlohmann::json to_json() const {
    return {{"controller", controller}, {"benchmark", benchmark}, {"task", task}, {"condition", condition},
            {"transform", transform}, {"seed", seed}, {"episode", episode}, {"success", success},
            {"invalid", invalid}, {"steps", steps}};
  }
  /// A missing or mistyped field is a ParseError naming it.
  static EpisodeRecord from_json(const nlohmann::json& j) {
    constexpr const char* call = "EpisodeRecord::from_json()";
    EpisodeRecord r;
    detail::read_field(call, j, "controller", r.controller);
    detail::read_field(call, j, "benchmark", r.benchmark);
    detail::read_field(call, j, "task", r.task);
    detail::read_field(call, j, "condition", r.condition);
    detail::read_field(call, j, "transform", r.transform);
    detail::read_field(call, j, "seed", r.seed);
    detail::read_field(call, j, "episode", r.episode);
    detail::read_field(call, j, "success", r.success);
    detail::read_field(call, j, "invalid", r.invalid);
    detail::read_field(call, j, "steps", r.steps);
    return r;
  }
};

/// One evaluation of BC+RL during fine-tuning.
struct CurvePoint {
  std::string benchmark, task, condition;
  std::uint64_t seed = 0;
  std::int64_t step = 0;    ///< environment steps done
  double success = 0;       ///< success rate of the evaluation episodes
  nlohmann::json to_json() const {
    return {{"benchmark", benchmark}, {"task", task}, {"condition", condition}, {"seed", seed}, {"step", step},
            {"success", success}};
  }
  static CurvePoint from_json(const nlohmann::json& j) {
    constexpr const char* call = "CurvePoint::from_json()";
    CurvePoint c;
    detail::read_field(call, j, "benchmark", c.benchmark);
    detail::read_field(call, j, "task", c.task);
    detail::read_field(call, j, "condition", c.condition);
    detail::read_field(call, j, "seed", c.seed);
    detail::read_field(call, j, "step", c.step);
    detail::read_field(call, j, "success", c.success);
    return c;
  }
};

/// Writes `text` to `path` atomically (io::atomic_write), creating the folder.
inline void write_text(const std::filesystem::path& path, const std::string& text) {
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path());
  io::atomic_write(path, [&](io::AtomicFile& f) { f.write(std::string_view(text)); });
}

inline std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  FEC_CHECK(in.good(), IoError, "read_text(): cannot open ", path.string());
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// The JSON lines of `path`; a bad line is a ParseError naming the file and the line.
inline std::vector<nlohmann::json> read_jsonl(const std::filesystem::path& path) {
  std::ifstream in(path);
  FEC_CHECK(in.good(), IoError, "read_jsonl(): cannot open ", path.string());
  std::vector<nlohmann::json> out;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    try {
      out.push_back(nlohmann::json::parse(line));
    } catch (const nlohmann::json::exception& e) {
      FEC_CHECK(false, ParseError, "read_jsonl(): ", path.string(), " line ", n, ": ", e.what());
    }
  }
  return out;
}

/// The results folder: unit markers, record files, models.
class Store {
 public:
  explicit Store(std::filesystem::path root) : root_(std::move(root)) { std::filesystem::create_directories(root_); }

  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path path(const std::string& relative) const { return root_ / relative; }

  bool done(const std::string& unit) const { return std::filesystem::exists(marker(unit)); }

  /// Marks `unit` finished with `info` (its wall time, counts), after its outputs are written.
  void finish(const std::string& unit, nlohmann::json info) const {
    info["unit"] = unit;
    write_text(marker(unit), info.dump(2) + "\n");
  }
  std::optional<nlohmann::json> info(const std::string& unit) const {
    if (!done(unit)) return std::nullopt;
    return nlohmann::json::parse(read_text(marker(unit)));
  }

  /// Writes a unit's records (JSON lines) in one atomic file.
  template <class Record>
  void write_records(const std::string& unit, const std::vector<Record>& records) const {
    std::string text;
    for (const Record& r : records) text += r.to_json().dump() + "\n";
    write_text(records_file(unit), text);
  }

  /// Every record file under records/ whose name starts with `kind` ("eval", "curve"), parsed.
  template <class Record>
  std::vector<Record> read_records(const std::string& kind) const {
    std::vector<Record> out;
    const auto dir = root_ / "records" / kind;
    if (!std::filesystem::exists(dir)) return out;
    std::vector<std::filesystem::path> files;
    for (const auto& e : std::filesystem::recursive_directory_iterator(dir))
      if (e.is_regular_file() && e.path().extension() == ".jsonl") files.push_back(e.path());
    std::sort(files.begin(), files.end());  // the same order on every run and every merge
    for (const auto& f : files)
      for (const auto& j : read_jsonl(f)) out.push_back(Record::from_json(j));
    return out;
  }

  /// Copies the record files and unit markers of another results folder into this one.
  void merge_from(const std::filesystem::path& other) const {
    FEC_CHECK(std::filesystem::is_directory(other), IoError, "Store::merge_from(): ", other.string(),
              " is not a results folder");
    for (const char* sub : {"records", "units"}) {
      const auto dir = other / sub;
      if (!std::filesystem::exists(dir)) continue;
      for (const auto& e : std::filesystem::recursive_directory_iterator(dir)) {
        if (!e.is_regular_file() || e.path().filename().string().rfind(".", 0) == 0) continue;
        const auto rel = std::filesystem::relative(e.path(), other);
        write_text(root_ / rel, read_text(e.path()));
      }
    }
  }

  std::filesystem::path records_file(const std::string& unit) const { return root_ / "records" / (unit + ".jsonl"); }
  std::filesystem::path marker(const std::string& unit) const { return root_ / "units" / (unit + ".json"); }

 private:
  std::filesystem::path root_;
};

// ---------------------------------------------------------------------------------------------
// Tables

/// mean and sample standard deviation (n - 1; 0 for a single value) of `v`.
struct MeanStd {
  double mean = 0, std = 0;
  int n = 0;
};

inline MeanStd mean_std(const std::vector<double>& v) {
  MeanStd m;
  m.n = static_cast<int>(v.size());
  if (v.empty()) return m;
  for (double x : v) m.mean += x;
  m.mean /= double(v.size());
  if (v.size() > 1) {
    double ss = 0;
    for (double x : v) ss += (x - m.mean) * (x - m.mean);
    m.std = std::sqrt(ss / double(v.size() - 1));
  }
  return m;
}

inline const std::vector<std::string>& condition_order() {
  static const std::vector<std::string> c{"NoFuture", "GTFuture", "GenFuture", "WrongFuture"};
  return c;
}
inline const std::vector<std::string>& controller_order() {
  static const std::vector<std::string> c{"BC", "BC+RL", "SFP"};
  return c;
}

/// One cell: success rate (%) per seed, then its mean and sample std over the seeds.
struct Cell {
  std::vector<double> per_seed;  ///< in seed order
  MeanStd stat;
  int episodes = 0;              ///< all seeds together
};

/// The success table: block (controller, benchmark) -> row (task, then "average") -> condition.
struct SuccessTable {
  std::vector<std::string> controllers, benchmarks, conditions;
  std::map<std::pair<std::string, std::string>, std::vector<std::string>> rows;  ///< tasks per block, in order
  std::map<std::tuple<std::string, std::string, std::string, std::string>, Cell> cells;  ///< (ctrl, bench, row, cond)

  const Cell* cell(const std::string& c, const std::string& b, const std::string& row, const std::string& cond) const {
    const auto it = cells.find({c, b, row, cond});
    return it == cells.end() ? nullptr : &it->second;
  }
};

/// Builds the success table from `records` (identity transform only), with tasks in
/// `task_order`. A task's per-seed rate is its successes over its episodes for that seed; the
/// "average" row's per-seed value is the mean of the tasks' rates for that seed.
inline SuccessTable success_table(const std::vector<EpisodeRecord>& records, const std::vector<std::string>& task_order) {
  SuccessTable t;
  std::set<std::string> benches;
  std::set<std::uint64_t> seeds;
  // (ctrl, bench, task, cond, seed) -> successes, episodes
  std::map<std::tuple<std::string, std::string, std::string, std::string, std::uint64_t>, std::pair<int, int>> counts;
  for (const auto& r : records) {
    if (r.transform != "identity") continue;
    auto& c = counts[{r.controller, r.benchmark, r.task, r.condition, r.seed}];
    c.first += r.success;
    c.second += 1;
    benches.insert(r.benchmark);
    seeds.insert(r.seed);
  }
  for (const auto& c : controller_order()) t.controllers.push_back(c);
  for (const auto& b : {"CALVIN", "RoboCasa"})
    if (benches.count(b)) t.benchmarks.push_back(b);
  t.conditions = condition_order();
  for (const auto& ctrl : t.controllers)
    for (const auto& bench : t.benchmarks) {
      std::vector<std::string> tasks;
      for (const auto& task : task_order) {
        bool any = false;
        for (const auto& cond : t.conditions)
          for (auto s : seeds) any = any || counts.count({ctrl, bench, task, cond, s});
        if (any) tasks.push_back(task);
      }
      if (tasks.empty()) continue;
      t.rows[{ctrl, bench}] = tasks;
      for (const auto& cond : t.conditions) {
        std::map<std::uint64_t, std::vector<double>> avg;  // seed -> task rates
        int avg_eps = 0;
        for (const auto& task : tasks) {
          Cell cell;
          for (auto s : seeds) {
            const auto it = counts.find({ctrl, bench, task, cond, s});
            if (it == counts.end()) continue;
            const double rate = 100.0 * it->second.first / it->second.second;
            cell.per_seed.push_back(rate);
            cell.episodes += it->second.second;
            avg[s].push_back(rate);
          }
          if (cell.per_seed.empty()) continue;
          cell.stat = mean_std(cell.per_seed);
          avg_eps += cell.episodes;
          t.cells[{ctrl, bench, task, cond}] = cell;
        }
        Cell a;
        for (auto& [s, rates] : avg) a.per_seed.push_back(mean_std(rates).mean);
        if (a.per_seed.empty()) continue;
        a.stat = mean_std(a.per_seed);
        a.episodes = avg_eps;
        t.cells[{ctrl, bench, "average", cond}] = a;
      }
    }
  return t;
}

inline std::string format_cell(const Cell* c) {
  if (c == nullptr) return "-";
  char buf[64];
  if (c->stat.n > 1) std::snprintf(buf, sizeof buf, "%.1f ± %.1f", c->stat.mean, c->stat.std);
  else std::snprintf(buf, sizeof buf, "%.1f", c->stat.mean);
  return buf;
}

/// The paper's Table I layout: a block per controller and benchmark, a row per task and the
/// average, a column per condition; "mean ± sample std over seeds" in %.
inline std::string success_markdown(const SuccessTable& t) {
  std::string out;
  for (const auto& ctrl : t.controllers)
    for (const auto& bench : t.benchmarks) {
      const auto it = t.rows.find({ctrl, bench});
      if (it == t.rows.end()) continue;
      out += "### " + ctrl + " on " + bench + "\n\n| task |";
      for (const auto& c : t.conditions) out += " " + c + " |";
      out += "\n|---|";
      for (std::size_t i = 0; i < t.conditions.size(); ++i) out += "---|";
      out += "\n";
      std::vector<std::string> rows = it->second;
      rows.push_back("average");
      for (const auto& row : rows) {
        out += "| " + (row == "average" ? std::string("**average**") : row) + " |";
        // Appended piece by piece: GCC 12 warns falsely (-Wstringop-overflow) on "literal" + std::string&&.
        for (const auto& c : t.conditions) (out += ' ') += format_cell(t.cell(ctrl, bench, row, c)) + " |";
        out += "\n";
      }
      out += "\n";
    }
  return out;
}

inline std::string success_csv(const SuccessTable& t) {
  std::string out = "controller,benchmark,task,condition,mean,std,seeds,episodes\n";
  for (const auto& [key, cell] : t.cells) {
    const auto& [ctrl, bench, row, cond] = key;
    char buf[96];
    std::snprintf(buf, sizeof buf, "%.4f,%.4f,%d,%d", cell.stat.mean, cell.stat.std, cell.stat.n, cell.episodes);
    out += ctrl + "," + bench + "," + row + "," + cond + "," + buf + "\n";
  }
  return out;
}

/// The temporal-robustness table: transform -> condition -> mean ± std over seeds of the
/// success rate over all tasks (robustness records of `controller`).
struct RobustnessTable {
  std::vector<std::string> transforms, conditions;
  std::map<std::pair<std::string, std::string>, Cell> cells;
};

inline RobustnessTable robustness_table(const std::vector<EpisodeRecord>& records, const std::string& controller,
                                        const std::vector<std::string>& transform_order) {
  RobustnessTable t;
  std::map<std::tuple<std::string, std::string, std::uint64_t>, std::pair<int, int>> counts;
  std::set<std::string> conds;
  for (const auto& r : records) {
    if (r.controller != controller || r.transform == "identity") continue;
    auto& c = counts[{r.transform, r.condition, r.seed}];
    c.first += r.success;
    c.second += 1;
    conds.insert(r.condition);
  }
  for (const auto& c : condition_order())
    if (conds.count(c)) t.conditions.push_back(c);
  for (const auto& tr : transform_order) {
    bool any = false;
    for (const auto& cond : t.conditions) {
      Cell cell;
      for (const auto& [key, v] : counts)
        if (std::get<0>(key) == tr && std::get<1>(key) == cond) {
          cell.per_seed.push_back(100.0 * v.first / v.second);
          cell.episodes += v.second;
        }
      if (cell.per_seed.empty()) continue;
      cell.stat = mean_std(cell.per_seed);
      t.cells[{tr, cond}] = cell;
      any = true;
    }
    if (any) t.transforms.push_back(tr);
  }
  return t;
}

inline std::string robustness_markdown(const RobustnessTable& t) {
  std::string out = "| transform |";
  for (const auto& c : t.conditions) out += " " + c + " |";
  out += "\n|---|";
  for (std::size_t i = 0; i < t.conditions.size(); ++i) out += "---|";
  out += "\n";
  for (const auto& tr : t.transforms) {
    out += "| " + tr + " |";
    for (const auto& c : t.conditions) {
      const auto it = t.cells.find({tr, c});
      (out += ' ') += format_cell(it == t.cells.end() ? nullptr : &it->second) + " |";
    }
    out += "\n";
  }
  return out;
}

inline std::string robustness_csv(const RobustnessTable& t) {
  std::string out = "transform,condition,mean,std,seeds,episodes\n";
  for (const auto& [key, cell] : t.cells) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "%.4f,%.4f,%d,%d", cell.stat.mean, cell.stat.std, cell.stat.n, cell.episodes);
    out += key.first + "," + key.second + "," + buf + "\n";
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Learning curves

/// condition -> step -> success (%) averaged over the tasks of `benchmark`, per seed, then mean
/// and sample std over the seeds.
struct Curves {
  std::map<std::string, std::map<std::int64_t, Cell>> by_condition;
};

inline Curves learning_curves(const std::vector<CurvePoint>& points, const std::string& benchmark) {
  std::map<std::tuple<std::string, std::int64_t, std::uint64_t>, std::vector<double>> per_seed;
  for (const auto& p : points)
    if (p.benchmark == benchmark) per_seed[{p.condition, p.step, p.seed}].push_back(100.0 * p.success);
  Curves c;
  for (const auto& [key, rates] : per_seed) {
    Cell& cell = c.by_condition[std::get<0>(key)][std::get<1>(key)];
    cell.per_seed.push_back(mean_std(rates).mean);
    cell.episodes += static_cast<int>(rates.size());
  }
  for (auto& [cond, steps] : c.by_condition)
    for (auto& [step, cell] : steps) cell.stat = mean_std(cell.per_seed);
  return c;
}

inline std::string curves_csv(const Curves& c) {
  std::string out = "condition,step,mean,std,seeds\n";
  for (const auto& cond : condition_order()) {
    const auto it = c.by_condition.find(cond);
    if (it == c.by_condition.end()) continue;
    for (const auto& [step, cell] : it->second) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "%lld,%.4f,%.4f,%d", static_cast<long long>(step), cell.stat.mean, cell.stat.std,
                    cell.stat.n);
      out += cond + "," + buf + "\n";
    }
  }
  return out;
}

}  // namespace fec::experiment
