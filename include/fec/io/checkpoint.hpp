// fec/io/checkpoint.hpp: training checkpoints (model, optimizer, lr scheduler, random
// generators, step, JSON metadata) in one safetensors file, written atomically, restored
// exactly, so a resumed run repeats the uninterrupted one bit for bit.
//
//   io::save_checkpoint<float>(path, {.module = net, .optimizer = &opt, .scheduler = &sched,
//                                     .generators = {{"data", &gen}}, .step = k,
//                                     .metadata = {{"run", "a"}}});
//   io::CheckpointInfo info = io::load_checkpoint<float>(path, {.module = net, .optimizer = &opt,
//                                     .scheduler = &sched, .generators = {{"data", &gen}}});
//
// File layout (tensor names; every scalar is a 0-dim tensor):
//   model.<name>                  parameters and buffers by their PyTorch names, dtype of T
//   optim.<key>                   Optimizer<T>::state_dict() (optim/optimizer.hpp naming), T
//   sched.<key>                   LrScheduler::state_dict<double>() (last_step, base_lr.<g>),
//                                 F64 whatever T is, so last_step stays exact beyond 2^24
//   rng.<name>.state              U64 [4]: the xoshiro256** words, bit for bit
//   rng.<name>.has_spare_normal   BOOL []: Box-Muller's kept second value...
//   rng.<name>.spare_normal       F64 []: ...and that value (F64 is stored as its own bits)
//   step                          I64 []
//   __metadata__ {"fec_checkpoint": "<JSON>"}, the JSON holding format_version, fec_version,
//   dtype ("F32"/"F64"), optimizer and scheduler names (or null), generator names, and the
//   user's "metadata" value.
// Nothing passes through a lossy conversion: model and optimizer tensors are stored in T's
// own dtype and a checkpoint loads only into the same T (ValueError otherwise).
//
// Writing goes through SafetensorsWriter::write, i.e. io::atomic_write (temporary file,
// fsync, rename): a failed or interrupted write leaves the previous checkpoint intact.
// Loading is all or nothing: the file is read and checked in full first (entries, dtypes,
// shapes, generator states, which parts it holds against the targets given); then the
// parts are loaded one by one, each validating before it changes anything, and if one
// refuses, those already loaded are put back as they were. So a checkpoint that does not
// fit leaves module, optimizer, scheduler and generators unchanged.
//
// Errors name the file: IoError (missing, unreadable, truncated), ParseError (not a
// checkpoint, malformed metadata or entries, corrupt generator state), ValueError (a
// valid checkpoint that does not fit the targets: other T, model keys, optimizer
// parameter count, missing parts).
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <set>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"
#include "fec/core/random.hpp"
#include "fec/core/tensor.hpp"
#include "fec/io/safetensors.hpp"
#include "fec/nn/module.hpp"
#include "fec/optim/lr_scheduler.hpp"
#include "fec/optim/optimizer.hpp"

namespace fec::io {

/// The fec release writing checkpoints (kept equal to project(VERSION) in the top-level
/// CMakeLists.txt; tests/io/checkpoint_test.cpp checks it).
inline constexpr std::string_view library_version = "0.1.0";
/// Version of the checkpoint layout above; load_checkpoint reads this version only.
inline constexpr int checkpoint_format_version = 1;
/// The "__metadata__" key holding the checkpoint's JSON.
inline constexpr std::string_view checkpoint_metadata_key = "fec_checkpoint";

/// Read access to any module's state (what save_checkpoint takes as `.module`). It refers
/// to the module, as the other fields of Checkpoint do: build it for the call.
template <std::floating_point T>
class ModuleView {
 public:
  ModuleView() = default;
  template <nn::ModuleOf<T> M>
  ModuleView(const M& m)  // NOLINT(google-explicit-constructor): `.module = net` reads naturally
      : module_(&m), tensors_([](const void* p) {
          const M& mod = *static_cast<const M*>(p);
          std::vector<std::pair<std::string, Tensor<T>>> out;
          for (auto& [name, var] : nn::named_parameters<T>(mod)) out.emplace_back(name, var.value());
          for (auto& [name, t] : nn::named_buffers<T>(mod)) out.emplace_back(name, t);
          return out;
        }) {}

  bool defined() const { return module_ != nullptr; }
  /// (name, tensor) for every parameter and buffer, sharing the module's storage.
  std::vector<std::pair<std::string, Tensor<T>>> tensors() const { return tensors_(module_); }

 private:
  const void* module_ = nullptr;
  std::vector<std::pair<std::string, Tensor<T>>> (*tensors_)(const void*) = nullptr;
};

/// Write access to any module's state (what load_checkpoint takes as `.module`).
template <std::floating_point T>
class ModuleRef {
 public:
  ModuleRef() = default;
  template <nn::ModuleOf<T> M>
  ModuleRef(M& m)  // NOLINT(google-explicit-constructor)
      : module_(&m),
        state_([](void* p) { return nn::state_dict<T>(*static_cast<M*>(p)); }),
        load_([](void* p, const nn::StateDict<T>& d) { nn::load_state_dict(*static_cast<M*>(p), d, true); }) {}

  bool defined() const { return module_ != nullptr; }
  /// A copy of the module's state.
  nn::StateDict<T> state_dict() const { return state_(module_); }
  /// Strict nn::load_state_dict (ValueError and no change when `dict` does not fit).
  void load_state_dict(const nn::StateDict<T>& dict) const { load_(module_, dict); }

 private:
  void* module_ = nullptr;
  nn::StateDict<T> (*state_)(void*) = nullptr;
  void (*load_)(void*, const nn::StateDict<T>&) = nullptr;
};

/// What save_checkpoint writes. Only `module` is required.
template <std::floating_point T>
struct Checkpoint {
  ModuleView<T> module = {};
  const optim::Optimizer<T>* optimizer = nullptr;
  const optim::LrScheduler* scheduler = nullptr;
  /// Named generators (data sampling, exploration noise, a Dropout's own stream, ...).
  std::vector<std::pair<std::string, const Generator*>> generators = {};
  /// Training step (>= 0).
  std::int64_t step = 0;
  /// Any JSON value the caller wants back (configuration, run name, metrics).
  nlohmann::json metadata = nlohmann::json::object();
};

/// Where load_checkpoint restores to. Only `module` is required.
template <std::floating_point T>
struct CheckpointTargets {
  ModuleRef<T> module = {};
  optim::Optimizer<T>* optimizer = nullptr;
  optim::LrScheduler* scheduler = nullptr;
  std::vector<std::pair<std::string, Generator*>> generators = {};
  /// true: every part in the file must have a target (and every target its part).
  /// false: parts of the file without a target are skipped (e.g. loading only the model
  /// for evaluation); a target whose part is missing is still an error.
  bool strict = true;
};

/// What a checkpoint says about itself (from its metadata and its step entry).
struct CheckpointInfo {
  std::int64_t step = 0;
  nlohmann::json metadata;
  int format_version = 0;
  std::string fec_version;
  std::string dtype;                     ///< "F32" or "F64": the T it was saved from
  std::optional<std::string> optimizer;  ///< Optimizer::name() when it holds optimizer state
  std::optional<std::string> scheduler;  ///< LrScheduler::name() when it holds scheduler state
  std::vector<std::string> generators;   ///< names of the generator states it holds
};

namespace detail {

inline constexpr std::string_view model_prefix = "model.";
inline constexpr std::string_view optim_prefix = "optim.";
inline constexpr std::string_view sched_prefix = "sched.";
inline constexpr std::string_view rng_prefix = "rng.";
inline constexpr std::string_view step_entry = "step";
inline constexpr std::string_view rng_fields[3] = {"state", "has_spare_normal", "spare_normal"};

inline std::string rng_entry(std::string_view name, std::string_view field) {
  return fec::detail::concat_message(rng_prefix, name, '.', field);
}

inline std::string file_label(const std::filesystem::path& path) { return '\'' + path.string() + '\''; }

/// Names must be non-empty and unique, pointers set; `call` prefixes the message.
template <class Ptr>
void check_generators(const std::vector<std::pair<std::string, Ptr>>& gens, std::string_view call) {
  std::set<std::string> seen;
  for (const auto& [name, g] : gens) {
    FEC_CHECK(!name.empty(), ValueError, call, ": a generator has an empty name");
    FEC_CHECK(g != nullptr, ValueError, call, ": generator '", name, "' is a null pointer");
    FEC_CHECK(seen.insert(name).second, ValueError, call, ": generator name '", name, "' appears twice");
  }
}

/// The parsed and checked content of a checkpoint file (read fully; nothing applied).
template <std::floating_point T>
struct CheckpointContent {
  CheckpointInfo info;
  nn::StateDict<T> model;
  optim::OptimizerState<T> optim;
  optim::OptimizerState<double> sched;
  std::map<std::string, Generator::Snapshot> generators;
};

inline CheckpointInfo parse_info(const SafetensorsFile& file, std::string_view where) {
  const auto it = file.metadata().find(std::string(checkpoint_metadata_key));
  FEC_CHECK(it != file.metadata().end(), ParseError, where, ": not an fec checkpoint (no \"",
            checkpoint_metadata_key, "\" entry in __metadata__)");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(it->second);
  } catch (const nlohmann::json::exception& e) {
    fail<ParseError>(where, ": the \"", checkpoint_metadata_key, "\" metadata is not valid JSON: ", e.what());
  }
  FEC_CHECK(j.is_object(), ParseError, where, ": the \"", checkpoint_metadata_key,
            "\" metadata must be a JSON object, got ", j.type_name());
  auto field = [&](const char* key, auto is_type, const char* type) -> const nlohmann::json& {
    FEC_CHECK(j.contains(key) && is_type(j[key]), ParseError, where, ": checkpoint metadata field \"", key,
              "\" must be ", type, ", got ", j.contains(key) ? j[key].dump() : std::string("nothing"));
    return j[key];
  };
  auto is_int = [](const nlohmann::json& v) { return v.is_number_integer(); };
  auto is_string = [](const nlohmann::json& v) { return v.is_string(); };
  auto is_name = [](const nlohmann::json& v) { return v.is_null() || v.is_string(); };
  auto is_names = [](const nlohmann::json& v) {
    return v.is_array() && std::all_of(v.begin(), v.end(), [](const auto& s) { return s.is_string(); });
  };

  CheckpointInfo info;
  const nlohmann::json& version = field("format_version", is_int, "an integer");
  FEC_CHECK(version.get<std::int64_t>() == checkpoint_format_version, ParseError, where,
            ": checkpoint format_version ", version.dump(), " is not supported (this fec reads version ",
            checkpoint_format_version, ")");
  info.format_version = checkpoint_format_version;
  info.fec_version = field("fec_version", is_string, "a string").get<std::string>();
  info.dtype = field("dtype", is_string, "a string").get<std::string>();
  FEC_CHECK(info.dtype == "F32" || info.dtype == "F64", ParseError, where, ": checkpoint dtype \"", info.dtype,
            "\" is neither F32 nor F64");
  for (auto [key, out] : {std::pair{"optimizer", &info.optimizer}, std::pair{"scheduler", &info.scheduler}}) {
    const nlohmann::json& v = field(key, is_name, "a string or null");
    if (v.is_string()) *out = v.get<std::string>();
  }
  for (const auto& g : field("generators", is_names, "an array of strings")) {
    const std::string name = g.get<std::string>();
    FEC_CHECK(!name.empty() && std::find(info.generators.begin(), info.generators.end(), name) ==
                                   info.generators.end(),
              ParseError, where, ": checkpoint generator names must be non-empty and unique, got ",
              j["generators"].dump());
    info.generators.push_back(name);
  }
  FEC_CHECK(j.contains("metadata"), ParseError, where, ": checkpoint metadata field \"metadata\" is missing");
  info.metadata = j["metadata"];
  return info;
}

/// Opens, parses and checks the whole file; every entry is read. `with_tensors` false:
/// only the info and the step (read_checkpoint_info).
template <std::floating_point T>
CheckpointContent<T> read_checkpoint(const std::filesystem::path& path, std::string_view call,
                                     bool with_tensors = true) {
  const std::string where = fec::detail::concat_message(call, ": ", file_label(path));
  const SafetensorsFile file = SafetensorsFile::open(path);  // IoError / ParseError naming the file
  CheckpointContent<T> c;
  c.info = parse_info(file, where);
  FEC_CHECK(!with_tensors || c.info.dtype == dtype_name(dtype_of<T>), ValueError, where, ": the checkpoint holds ",
            c.info.dtype, " state; it loads into T = ", c.info.dtype == "F32" ? "float" : "double",
            ", not T = ", std::is_same_v<T, float> ? "float" : "double", " (a conversion would not resume exactly)");

  std::vector<std::string> problems;
  auto expect = [&](const SafetensorsEntry& e, Dtype dtype, const std::vector<std::int64_t>* shape) {
    bool ok = true;
    if (e.dtype != dtype) {
      problems.push_back(fec::detail::concat_message(e.name, ": dtype ", dtype_name(e.dtype), ", expected ",
                                                     dtype_name(dtype)));
      ok = false;
    }
    if (shape && e.shape != *shape) {
      problems.push_back(fec::detail::concat_message(e.name, ": shape ", shape_text(e.shape),
                                                     ", expected ", shape_text(*shape)));
      ok = false;
    }
    return ok;
  };
  const std::vector<std::int64_t> scalar{}, words{4};
  auto read_tensor = [&]<std::floating_point U>(const SafetensorsEntry& e, U) {
    Tensor<U> t = Tensor<U>::empty(Shape(e.shape.begin(), e.shape.end()));
    file.read_into<U>(e.name, t.span());
    return t;
  };

  bool has_step = false;
  std::map<std::string, std::array<bool, 3>> rng_seen;
  for (const SafetensorsEntry& e : file.entries()) {
    const std::string_view n = e.name;
    if (n == step_entry) {
      has_step = true;
      if (!expect(e, Dtype::I64, &scalar)) continue;
      const auto v = file.read_as<std::int64_t>(n);
      if (v[0] < 0) problems.push_back(fec::detail::concat_message("step: ", v[0], " is negative"));
      c.info.step = v[0];
      continue;
    }
    if (!with_tensors) continue;
    const bool is_model = n.starts_with(model_prefix), is_optim = n.starts_with(optim_prefix),
               is_sched = n.starts_with(sched_prefix);
    if ((is_optim && !c.info.optimizer) || (is_sched && !c.info.scheduler)) {
      problems.push_back(e.name + ": unexpected entry (the metadata lists no " +
                         (is_optim ? "optimizer" : "scheduler") + ")");
      continue;
    }
    if ((is_model || is_optim) && expect(e, dtype_of<T>, nullptr))
      (is_optim ? c.optim : c.model).emplace(std::string(n.substr((is_optim ? optim_prefix : model_prefix).size())),
                                             read_tensor(e, T{}));
    if (is_sched && expect(e, Dtype::F64, nullptr))
      c.sched.emplace(std::string(n.substr(sched_prefix.size())), read_tensor(e, double{}));
    if (is_model || is_optim || is_sched) continue;
    if (n.starts_with(rng_prefix)) {
      const std::string_view rest = n.substr(rng_prefix.size());
      const auto dot = rest.rfind('.');
      const std::string name(rest.substr(0, dot == std::string_view::npos ? 0 : dot));
      const std::string_view field = dot == std::string_view::npos ? rest : rest.substr(dot + 1);
      const auto f = std::find(std::begin(rng_fields), std::end(rng_fields), field) - std::begin(rng_fields);
      if (name.empty() || f == 3 ||
          std::find(c.info.generators.begin(), c.info.generators.end(), name) == c.info.generators.end()) {
        problems.push_back(e.name + ": unexpected entry (not a field of a generator listed in the metadata)");
        continue;
      }
      rng_seen[name][static_cast<std::size_t>(f)] = true;
      Generator::Snapshot& s = c.generators[name];
      if (f == 0 && expect(e, Dtype::U64, &words)) {
        file.read_into<std::uint64_t>(n, std::span<std::uint64_t>(s.state));
        if (std::all_of(s.state.begin(), s.state.end(), [](std::uint64_t w) { return w == 0; }))
          problems.push_back(e.name + ": all four words are zero, which is not a xoshiro256** state");
      } else if (f == 1 && expect(e, Dtype::BOOL, &scalar)) {
        file.read_into<bool>(n, std::span<bool>(&s.has_spare_normal, 1));  // ParseError for a byte not 0/1
      } else if (f == 2 && expect(e, Dtype::F64, &scalar)) {
        file.read_into<double>(n, std::span<double>(&s.spare_normal, 1));
      }
      continue;
    }
    problems.push_back(e.name + ": unexpected entry");
  }
  if (!has_step) problems.push_back("step: missing");
  if (with_tensors) {
    for (const auto& name : c.info.generators)
      for (std::size_t f = 0; f < 3; ++f)
        if (!rng_seen[name][f]) problems.push_back(rng_entry(name, rng_fields[f]) + ": missing");
    if (c.info.optimizer && c.optim.empty())
      problems.push_back("optim.*: the metadata lists optimizer " + *c.info.optimizer + " but no entry holds its state");
    if (c.info.scheduler && c.sched.empty())
      problems.push_back("sched.*: the metadata lists scheduler " + *c.info.scheduler + " but no entry holds its state");
  }
  if (!problems.empty()) {
    std::string msg;
    for (const auto& p : problems) msg += "\n  " + p;
    fail<ParseError>(where, ": malformed checkpoint:", msg);
  }
  return c;
}

/// Applies `apply` to each part in turn; if one throws ValueError, the undo actions of
/// the parts already applied run (newest first) and the error is rethrown naming the part.
class PartLoader {
 public:
  explicit PartLoader(std::string where) : where_(std::move(where)) {}
  /// `apply` changes the part or throws ValueError without changing it; `undo` puts the
  /// part back as it was before `apply` (captured before apply runs).
  void load(std::string_view part, const std::function<void()>& apply, std::function<void()> undo) {
    try {
      apply();
    } catch (const ValueError& e) {
      rollback();
      fail<ValueError>(where_, ": the ", part, " state does not fit: ", e.what());
    } catch (...) {
      rollback();
      throw;
    }
    undo_.push_back(std::move(undo));
  }

 private:
  void rollback() {
    for (auto it = undo_.rbegin(); it != undo_.rend(); ++it) (*it)();
  }

  std::string where_;
  std::vector<std::function<void()>> undo_;
};

}  // namespace detail

/// Writes a checkpoint atomically (see the file comment). Throws ValueError for bad
/// arguments (no module, unnamed / duplicate / null generators, negative step, metadata
/// that is not valid UTF-8) before touching the file, IoError if the file cannot be
/// written (the previous file at `path` is then intact).
template <std::floating_point T>
void save_checkpoint(const std::filesystem::path& path, const Checkpoint<T>& ckpt) {
  constexpr std::string_view call = "save_checkpoint()";
  const std::string where = fec::detail::concat_message(call, ": ", detail::file_label(path));
  FEC_CHECK(ckpt.module.defined(), ValueError, where, ": .module is required");
  FEC_CHECK(ckpt.step >= 0, ValueError, where, ": step must be >= 0, got ", ckpt.step);
  detail::check_generators(ckpt.generators, where);

  nlohmann::json j = {
      {"format_version", checkpoint_format_version},
      {"fec_version", library_version},
      {"dtype", dtype_name(dtype_of<T>)},
      {"optimizer", ckpt.optimizer ? nlohmann::json(ckpt.optimizer->name()) : nlohmann::json(nullptr)},
      {"scheduler", ckpt.scheduler ? nlohmann::json(ckpt.scheduler->name()) : nlohmann::json(nullptr)},
      {"generators", nlohmann::json::array()},
      {"metadata", ckpt.metadata},
  };
  for (const auto& [name, g] : ckpt.generators) j["generators"].push_back(name);
  std::string json_text;
  try {
    json_text = j.dump();  // strict UTF-8 check
  } catch (const nlohmann::json::exception& e) {
    fail<ValueError>(where, ": the metadata cannot be written as JSON: ", e.what());
  }

  SafetensorsWriter w;
  w.set_metadata(std::string(checkpoint_metadata_key), json_text);
  // The writer borrows tensor bytes (add_view); everything borrowed lives until write().
  const auto model = ckpt.module.tensors();
  for (const auto& [name, t] : model)
    w.add_view(std::string(detail::model_prefix) + name, Shape(t.shape()), t.span());
  const optim::OptimizerState<T> optim = ckpt.optimizer ? ckpt.optimizer->state_dict() : optim::OptimizerState<T>{};
  for (const auto& [key, t] : optim) w.add_view(std::string(detail::optim_prefix) + key, Shape(t.shape()), t.span());
  const optim::OptimizerState<double> sched =
      ckpt.scheduler ? ckpt.scheduler->template state_dict<double>() : optim::OptimizerState<double>{};
  for (const auto& [key, t] : sched) w.add_view(std::string(detail::sched_prefix) + key, Shape(t.shape()), t.span());
  for (const auto& [name, g] : ckpt.generators) {
    const Generator::Snapshot s = g->snapshot();
    w.add(detail::rng_entry(name, "state"), {4}, s.state);
    w.add(detail::rng_entry(name, "has_spare_normal"), {}, std::array<bool, 1>{s.has_spare_normal});
    w.add(detail::rng_entry(name, "spare_normal"), {}, std::array<double, 1>{s.spare_normal});
  }
  w.add(std::string(detail::step_entry), {}, std::array<std::int64_t, 1>{ckpt.step});
  w.write(path);
}

/// Reads a checkpoint's step and metadata without loading anything (checks the metadata
/// and the step entry only).
inline CheckpointInfo read_checkpoint_info(const std::filesystem::path& path) {
  return detail::read_checkpoint<double>(path, "read_checkpoint_info()", /*with_tensors=*/false).info;
}

/// Restores every target from the checkpoint at `path` and returns its step and metadata.
/// All or nothing (see the file comment); errors name the file.
template <std::floating_point T>
CheckpointInfo load_checkpoint(const std::filesystem::path& path, const CheckpointTargets<T>& targets) {
  constexpr std::string_view call = "load_checkpoint()";
  const std::string where = fec::detail::concat_message(call, ": ", detail::file_label(path));
  FEC_CHECK(targets.module.defined(), ValueError, where, ": .module is required");
  detail::check_generators(targets.generators, where);

  detail::CheckpointContent<T> c = detail::read_checkpoint<T>(path, call);
  const CheckpointInfo& info = c.info;

  // Which parts the file holds against the targets given.
  std::vector<std::string> problems;
  auto match = [&](const char* part, const std::optional<std::string>& stored, const char* target_name) {
    if (target_name && !stored) {
      problems.push_back(fec::detail::concat_message("a ", part, " was given but the checkpoint holds no ", part,
                                                     " state"));
    } else if (target_name && *stored != target_name) {
      problems.push_back(fec::detail::concat_message("the checkpoint holds ", part, " state of ", *stored,
                                                     ", the target is ", target_name));
    } else if (!target_name && stored && targets.strict) {
      problems.push_back(fec::detail::concat_message("the checkpoint holds ", part, " state (", *stored, ") but no ",
                                                     part, " was given (strict = false skips it)"));
    }
  };
  match("optimizer", info.optimizer, targets.optimizer ? targets.optimizer->name().c_str() : nullptr);
  match("scheduler", info.scheduler, targets.scheduler ? targets.scheduler->name() : nullptr);
  for (const auto& [name, g] : targets.generators)
    if (!c.generators.contains(name)) problems.push_back("generator '" + name + "' is not in the checkpoint");
  if (targets.strict)
    for (const auto& name : info.generators)
      if (std::none_of(targets.generators.begin(), targets.generators.end(),
                       [&](const auto& t) { return t.first == name; }))
        problems.push_back("the checkpoint holds generator '" + name + "' but no target of that name was given");
  if (!problems.empty()) {
    std::string msg;
    for (const auto& p : problems) msg += "\n  " + p;
    fail<ValueError>(where, ": the checkpoint does not match the targets:", msg);
  }

  // Each load validates before it changes anything; a refusal undoes the earlier parts.
  detail::PartLoader loader(where);
  const ModuleRef<T>& module = targets.module;
  loader.load("model", [&] { module.load_state_dict(c.model); },
              [&module, old = module.state_dict()] { module.load_state_dict(old); });
  if (optim::Optimizer<T>* opt = targets.optimizer)
    loader.load("optimizer", [&] { opt->load_state_dict(c.optim); },
                [opt, old = opt->state_dict()] { opt->load_state_dict(old); });
  if (optim::LrScheduler* sched = targets.scheduler)
    loader.load("scheduler", [&] { sched->template load_state_dict<double>(c.sched); },
                [sched, old = sched->template state_dict<double>()] { sched->template load_state_dict<double>(old); });
  for (const auto& [name, g] : targets.generators) g->restore(c.generators.at(name));
  return info;
}

}  // namespace fec::io
