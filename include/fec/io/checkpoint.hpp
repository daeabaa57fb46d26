// fec/io/checkpoint.hpp: training checkpoints in one safetensors file, written atomically,
// restored exactly, so a resumed run repeats the uninterrupted one bit for bit. A checkpoint
// holds any number of named modules, optimizers and lr schedulers, extra named tensors (a
// replay buffer's arrays), named random generators, the step and JSON metadata:
//
//   io::save_checkpoint<float>(path, {.modules = {{"actor", actor}, {"critic", critic},
//                                                 {"actor_target", actor_target}, ...},
//                                     .optimizers = {{"actor", &actor_opt}, {"critic", &critic_opt}},
//                                     .schedulers = {{"actor", &actor_sched}},
//                                     .tensors = {{"replay.obs", obs}, {"replay.reward", reward}},
//                                     .generators = {{"data", &gen}}, .step = k,
//                                     .metadata = {{"replay_size", n}}});
//   io::CheckpointInfo info = io::load_checkpoint<float>(path, {.modules = {{"actor", actor}, ...},
//                                     .optimizers = {...}, .schedulers = {...},
//                                     .tensors = {{"replay.obs", &obs}, ...}, .generators = {...}});
//
// One-model runs can keep writing `.module = net, .optimizer = &opt, .scheduler = &sched`:
// these are the parts named "model", "optimizer" and "scheduler", so a file saved either way
// loads either way. Names are non-empty, contain no '/', and are unique within their kind.
//
// File layout (tensor names; every scalar is a 0-dim tensor):
//   module/<name>/<key>            parameters and buffers by their PyTorch names, dtype of T
//   optim/<name>/<key>             Optimizer<T>::state_dict() (optim/optimizer.hpp naming), T
//   sched/<name>/<key>             LrScheduler::state_dict<double>() (last_step, base_lr.<g>),
//                                  F64 whatever T is, so last_step stays exact beyond 2^24
//   tensor/<name>                  an extra tensor, dtype of T
//   rng/<name>/state               U64 [4]: the xoshiro256** words, bit for bit
//   rng/<name>/has_spare_normal    BOOL []: Box-Muller's kept second value...
//   rng/<name>/spare_normal        F64 []: ...and that value (F64 is stored as its own bits)
//   step                           I64 []
//   __metadata__ {"fec_checkpoint": "<JSON>"}, the JSON holding format_version (2),
//   fec_version, dtype ("F32"/"F64"), "modules" (names, in the order given), "optimizers"
//   and "schedulers" (name -> Optimizer::name() / LrScheduler::name()), "tensors" and
//   "generators" (names), and the user's "metadata" value.
// Nothing passes through a lossy conversion: module, optimizer and extra tensors are stored
// in T's own dtype and a checkpoint loads only into the same T (ValueError otherwise).
// Format version 1 (one model, "model."/"optim."/"sched."/"rng." names) is not read.
//
// Writing goes through SafetensorsWriter::write, i.e. io::atomic_write (temporary file,
// fsync, rename): a failed or interrupted write leaves the previous checkpoint intact (and
// the next successful write removes the interrupted one's temporary).
// Loading is all or nothing: the file is read and checked in full first (entries, dtypes,
// shapes, generator states, which parts it holds against the targets given, by kind and
// name); then modules, optimizers and schedulers are loaded one by one, each validating
// before it changes anything, and if one refuses, those already loaded are put back as they
// were; extra tensors and generators, which cannot refuse, come last. So a checkpoint that
// does not fit leaves every target unchanged. An extra tensor target is replaced by the
// stored tensor (its shape and a new storage: other handles to the old storage keep the
// old values).
//
// Errors name the file: IoError (missing, unreadable, truncated), ParseError (not a
// checkpoint, malformed metadata or entries, corrupt generator state), ValueError (a
// valid checkpoint that does not fit the targets: other T, a name given but not stored or
// stored but not given, model keys, optimizer parameter count, another optimizer kind).
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <list>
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
inline constexpr int checkpoint_format_version = 2;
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

/// What save_checkpoint writes. At least one module is required (`module` or `modules`).
template <std::floating_point T>
struct Checkpoint {
  /// The one-model shorthands: the parts named "model", "optimizer" and "scheduler".
  ModuleView<T> module = {};
  const optim::Optimizer<T>* optimizer = nullptr;
  const optim::LrScheduler* scheduler = nullptr;
  /// Named parts (e.g. TD3: actor, critic, actor_target, critic_target; two optimizers).
  std::vector<std::pair<std::string, ModuleView<T>>> modules = {};
  std::vector<std::pair<std::string, const optim::Optimizer<T>*>> optimizers = {};
  std::vector<std::pair<std::string, const optim::LrScheduler*>> schedulers = {};
  /// Extra tensors (a replay buffer's arrays), stored in T.
  std::vector<std::pair<std::string, Tensor<T>>> tensors = {};
  /// Named generators (data sampling, exploration noise, a Dropout's own stream, ...).
  std::vector<std::pair<std::string, const Generator*>> generators = {};
  /// Training step (>= 0).
  std::int64_t step = 0;
  /// Any JSON value the caller wants back (configuration, run name, metrics, buffer sizes).
  nlohmann::json metadata = nlohmann::json::object();
};

/// Where load_checkpoint restores to. At least one module is required.
template <std::floating_point T>
struct CheckpointTargets {
  ModuleRef<T> module = {};                   ///< the part "model"
  optim::Optimizer<T>* optimizer = nullptr;   ///< the part "optimizer"
  optim::LrScheduler* scheduler = nullptr;    ///< the part "scheduler"
  std::vector<std::pair<std::string, ModuleRef<T>>> modules = {};
  std::vector<std::pair<std::string, optim::Optimizer<T>*>> optimizers = {};
  std::vector<std::pair<std::string, optim::LrScheduler*>> schedulers = {};
  /// Each is replaced by the stored tensor of that name (shape and storage).
  std::vector<std::pair<std::string, Tensor<T>*>> tensors = {};
  std::vector<std::pair<std::string, Generator*>> generators = {};
  /// true: every part in the file must have a target (and every target its part).
  /// false: parts of the file without a target are skipped (e.g. loading only the actor
  /// for evaluation); a target whose part is missing is still an error.
  bool strict = true;
};

/// What a checkpoint says about itself (from its metadata and its step entry).
struct CheckpointInfo {  // NOLINT(bugprone-exception-escape): clang-tidy 14 flags its implicit members
  std::int64_t step = 0;
  nlohmann::json metadata;
  int format_version = 0;
  std::string fec_version;
  std::string dtype;                                ///< "F32" or "F64": the T it was saved from
  std::vector<std::string> modules;                 ///< module names, in the order given
  std::map<std::string, std::string> optimizers;    ///< name -> Optimizer::name()
  std::map<std::string, std::string> schedulers;    ///< name -> LrScheduler::name()
  std::vector<std::string> tensors;                 ///< extra tensor names
  std::vector<std::string> generators;              ///< generator names
  std::optional<std::string> optimizer;  ///< Optimizer::name() of the part "optimizer" (.optimizer), if any
  std::optional<std::string> scheduler;  ///< LrScheduler::name() of the part "scheduler" (.scheduler), if any
};

namespace detail {

inline constexpr std::string_view module_prefix = "module/";
inline constexpr std::string_view optim_prefix = "optim/";
inline constexpr std::string_view sched_prefix = "sched/";
inline constexpr std::string_view tensor_prefix = "tensor/";
inline constexpr std::string_view rng_prefix = "rng/";
inline constexpr std::string_view step_entry = "step";
inline constexpr std::string_view rng_fields[3] = {"state", "has_spare_normal", "spare_normal"};
inline constexpr std::string_view single_module = "model";
inline constexpr std::string_view single_optimizer = "optimizer";
inline constexpr std::string_view single_scheduler = "scheduler";

inline std::string part_entry(std::string_view prefix, std::string_view name, std::string_view key) {
  return fec::detail::concat_message(prefix, name, '/', key);
}

inline std::string file_label(const std::filesystem::path& path) { return '\'' + path.string() + '\''; }

inline bool valid_part_name(std::string_view name) { return !name.empty() && name.find('/') == std::string_view::npos; }

inline std::string join_names(const std::vector<std::string>& names) {
  if (names.empty()) return "none";
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "'" : ", '") + n + "'";
  return out;
}

/// The single shorthand (when set) first, then the named parts; names checked: non-empty,
/// no '/', unique, pointers set. `kind` ("module", ...) and `call` go into messages.
template <class V>
std::vector<std::pair<std::string, V>> merge_parts(std::string_view kind, std::string_view call,
                                                   std::string_view single_name, std::string_view single_field,
                                                   std::optional<V> single,
                                                   const std::vector<std::pair<std::string, V>>& named,
                                                   bool (*is_set)(const V&)) {
  std::vector<std::pair<std::string, V>> out;
  if (single) out.emplace_back(std::string(single_name), *single);
  out.insert(out.end(), named.begin(), named.end());
  std::set<std::string> seen;
  for (const auto& [name, v] : out) {
    FEC_CHECK(valid_part_name(name), ValueError, call, ": ", kind, " name '", name,
              "' must be non-empty and contain no '/'");
    FEC_CHECK(is_set(v), ValueError, call, ": ", kind, " '", name, "' is null");
    FEC_CHECK(seen.insert(name).second, ValueError, call, ": ", kind, " name '", name, "' appears twice",
              single && name == single_name ? fec::detail::concat_message(" (", single_field, " is the ", kind, " '",
                                                                          single_name, "')")
                                            : std::string());
  }
  return out;
}

template <class P>
bool pointer_set(P const& p) {
  return p != nullptr;
}

/// The parsed and checked content of a checkpoint file (read fully; nothing applied).
template <std::floating_point T>
struct CheckpointContent {  // NOLINT(bugprone-exception-escape): clang-tidy 14 flags its implicit members
  CheckpointInfo info;
  std::map<std::string, nn::StateDict<T>> modules;
  std::map<std::string, optim::OptimizerState<T>> optimizers;
  std::map<std::string, optim::OptimizerState<double>> schedulers;
  std::map<std::string, Tensor<T>> tensors;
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
  auto is_names = [](const nlohmann::json& v) {
    return v.is_array() && std::all_of(v.begin(), v.end(), [](const auto& s) { return s.is_string(); });
  };
  auto is_typed_names = [](const nlohmann::json& v) {
    return v.is_object() && std::all_of(v.begin(), v.end(), [](const auto& s) { return s.is_string(); });
  };
  auto check_name = [&](const char* key, const std::string& name) {
    FEC_CHECK(valid_part_name(name), ParseError, where, ": checkpoint metadata field \"", key,
              "\": name '", name, "' must be non-empty and contain no '/'");
  };
  auto names = [&](const char* key) {
    std::vector<std::string> out;
    for (const auto& g : field(key, is_names, "an array of strings")) {
      std::string name = g.get<std::string>();
      check_name(key, name);
      FEC_CHECK(std::find(out.begin(), out.end(), name) == out.end(), ParseError, where,
                ": checkpoint metadata field \"", key, "\" lists '", name, "' twice");
      out.push_back(std::move(name));
    }
    return out;
  };
  auto typed_names = [&](const char* key) {
    std::map<std::string, std::string> out;
    for (const auto& [name, type] : field(key, is_typed_names, "an object of strings").items()) {
      check_name(key, name);
      out.emplace(name, type.get<std::string>());
    }
    return out;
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
  info.modules = names("modules");
  info.optimizers = typed_names("optimizers");
  info.schedulers = typed_names("schedulers");
  info.tensors = names("tensors");
  info.generators = names("generators");
  if (auto o = info.optimizers.find(std::string(single_optimizer)); o != info.optimizers.end()) info.optimizer = o->second;
  if (auto o = info.schedulers.find(std::string(single_scheduler)); o != info.schedulers.end()) info.scheduler = o->second;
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
  auto expect = [&](const SafetensorsEntry& e, Dtype dtype, const Shape* shape) {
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
  const Shape scalar{}, words{4};
  auto read_tensor = [&]<std::floating_point U>(const SafetensorsEntry& e, U) {
    Tensor<U> t = Tensor<U>::empty(e.shape);  // e.shape was checked when the header was parsed
    file.read_into<U>(e.name, t.span());
    return t;
  };
  auto listed = [](const auto& names, const std::string& name) {
    if constexpr (requires { names.find(name); }) return names.contains(name);
    else return std::find(names.begin(), names.end(), name) != names.end();
  };
  for (const auto& name : c.info.modules) c.modules[name];  // a module may have no state at all

  bool has_step = false;
  std::map<std::string, std::array<bool, 3>> rng_seen;
  for (const SafetensorsEntry& e : file.entries()) {
    const std::string_view n = e.name;
    if (n == step_entry) {
      has_step = true;
      if (!expect(e, Dtype::i64, &scalar)) continue;
      const auto v = file.read_as<std::int64_t>(n);
      if (v[0] < 0) problems.push_back(fec::detail::concat_message("step: ", v[0], " is negative"));
      c.info.step = v[0];
      continue;
    }
    if (!with_tensors) continue;
    // <kind>/<name>/<key> (tensor/<name>): the kind, the name and the rest.
    const auto slash = n.find('/');
    const std::string_view kind = slash == std::string_view::npos ? n : n.substr(0, slash + 1);
    const std::string_view rest = slash == std::string_view::npos ? std::string_view() : n.substr(slash + 1);
    const auto second = rest.find('/');
    const std::string name(kind == tensor_prefix ? rest : rest.substr(0, second));
    const std::string key(kind == tensor_prefix || second == std::string_view::npos ? std::string_view()
                                                                                    : rest.substr(second + 1));
    auto unexpected = [&](std::string_view why) { problems.push_back(e.name + ": unexpected entry (" + std::string(why) + ")"); };
    if (kind == module_prefix || kind == optim_prefix || kind == sched_prefix) {
      const char* what = kind == module_prefix ? "module" : kind == optim_prefix ? "optimizer" : "scheduler";
      const bool known = kind == module_prefix   ? listed(c.info.modules, name)
                         : kind == optim_prefix ? listed(c.info.optimizers, name)
                                                : listed(c.info.schedulers, name);
      if (second == std::string_view::npos || key.empty()) {
        unexpected(fec::detail::concat_message("expected ", kind, "<name>/<key>"));
      } else if (!known) {
        unexpected(fec::detail::concat_message("the metadata lists no ", what, " '", name, "'"));
      } else if (kind == sched_prefix) {
        if (expect(e, Dtype::f64, nullptr)) c.schedulers[name].emplace(key, read_tensor(e, double{}));
      } else if (expect(e, dtype_of<T>, nullptr)) {
        (kind == module_prefix ? c.modules[name] : c.optimizers[name]).emplace(key, read_tensor(e, T{}));
      }
      continue;
    }
    if (kind == tensor_prefix) {
      if (name.find('/') != std::string::npos || !listed(c.info.tensors, name)) {
        unexpected(fec::detail::concat_message("the metadata lists no tensor '", name, "'"));
      } else if (expect(e, dtype_of<T>, nullptr)) {
        c.tensors.emplace(name, read_tensor(e, T{}));
      }
      continue;
    }
    if (kind == rng_prefix) {
      const auto f = std::find(std::begin(rng_fields), std::end(rng_fields), key) - std::begin(rng_fields);
      if (f == 3 || !listed(c.info.generators, name)) {
        unexpected("not a field of a generator listed in the metadata");
        continue;
      }
      rng_seen[name][static_cast<std::size_t>(f)] = true;
      Generator::Snapshot& snap = c.generators[name];
      if (f == 0 && expect(e, Dtype::u64, &words)) {
        file.read_into<std::uint64_t>(n, std::span<std::uint64_t>(snap.state));
        if (std::all_of(snap.state.begin(), snap.state.end(), [](std::uint64_t w) { return w == 0; }))
          problems.push_back(e.name + ": all four words are zero, which is not a xoshiro256** state");
      } else if (f == 1 && expect(e, Dtype::boolean, &scalar)) {
        file.read_into<bool>(n, std::span<bool>(&snap.has_spare_normal, 1));  // ParseError for a byte not 0/1
      } else if (f == 2 && expect(e, Dtype::f64, &scalar)) {
        file.read_into<double>(n, std::span<double>(&snap.spare_normal, 1));
      }
      continue;
    }
    problems.push_back(e.name + ": unexpected entry");
  }
  if (!has_step) problems.emplace_back("step: missing");
  if (with_tensors) {
    for (const auto& name : c.info.generators)
      for (std::size_t f = 0; f < 3; ++f)
        if (!rng_seen[name][f]) problems.push_back(part_entry(rng_prefix, name, rng_fields[f]) + ": missing");
    for (const auto& [name, type] : c.info.optimizers)
      if (!c.optimizers.contains(name))
        problems.push_back(part_entry(optim_prefix, name, "*") + ": the metadata lists optimizer '" + name + "' (" +
                           type + ") but no entry holds its state");
    for (const auto& [name, type] : c.info.schedulers)
      if (!c.schedulers.contains(name))
        problems.push_back(part_entry(sched_prefix, name, "*") + ": the metadata lists scheduler '" + name + "' (" +
                           type + ") but no entry holds its state");
    for (const auto& name : c.info.tensors)
      if (!c.tensors.contains(name)) problems.push_back(std::string(tensor_prefix) + name + ": missing");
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
/// arguments (no module, bad / duplicate / null names, undefined tensors, negative step,
/// metadata that is not valid UTF-8) before touching the file, IoError if the file cannot
/// be written (the previous file at `path` is then intact).
template <std::floating_point T>
void save_checkpoint(const std::filesystem::path& path, const Checkpoint<T>& ckpt) {
  constexpr std::string_view call = "save_checkpoint()";
  const std::string where = fec::detail::concat_message(call, ": ", detail::file_label(path));
  using Opt = const optim::Optimizer<T>*;
  using Sched = const optim::LrScheduler*;
  const auto modules = detail::merge_parts<ModuleView<T>>(
      "module", where, detail::single_module, ".module",
      ckpt.module.defined() ? std::optional<ModuleView<T>>(ckpt.module) : std::nullopt, ckpt.modules,
      [](const ModuleView<T>& m) { return m.defined(); });
  const auto optimizers = detail::merge_parts<Opt>(
      "optimizer", where, detail::single_optimizer, ".optimizer",
      ckpt.optimizer ? std::optional<Opt>(ckpt.optimizer) : std::nullopt, ckpt.optimizers, detail::pointer_set<Opt>);
  const auto schedulers = detail::merge_parts<Sched>(
      "scheduler", where, detail::single_scheduler, ".scheduler",
      ckpt.scheduler ? std::optional<Sched>(ckpt.scheduler) : std::nullopt, ckpt.schedulers,
      detail::pointer_set<Sched>);
  const auto tensors = detail::merge_parts<Tensor<T>>("tensor", where, "", "", std::nullopt, ckpt.tensors,
                                                      [](const Tensor<T>& t) { return t.defined(); });
  const auto generators = detail::merge_parts<const Generator*>("generator", where, "", "", std::nullopt,
                                                                ckpt.generators, detail::pointer_set<const Generator*>);
  FEC_CHECK(!modules.empty(), ValueError, where, ": a module is required (.module or .modules)");
  FEC_CHECK(ckpt.step >= 0, ValueError, where, ": step must be >= 0, got ", ckpt.step);

  nlohmann::json j = {
      {"format_version", checkpoint_format_version},
      {"fec_version", library_version},
      {"dtype", dtype_name(dtype_of<T>)},
      {"modules", nlohmann::json::array()},
      {"optimizers", nlohmann::json::object()},
      {"schedulers", nlohmann::json::object()},
      {"tensors", nlohmann::json::array()},
      {"generators", nlohmann::json::array()},
      {"metadata", ckpt.metadata},
  };
  for (const auto& [name, m] : modules) j["modules"].push_back(name);
  for (const auto& [name, o] : optimizers) j["optimizers"][name] = o->name();
  for (const auto& [name, s] : schedulers) j["schedulers"][name] = s->name();
  for (const auto& [name, t] : tensors) j["tensors"].push_back(name);
  for (const auto& [name, g] : generators) j["generators"].push_back(name);
  std::string json_text;
  try {
    json_text = j.dump();  // strict UTF-8 check
  } catch (const nlohmann::json::exception& e) {
    fail<ValueError>(where, ": the metadata cannot be written as JSON: ", e.what());
  }

  SafetensorsWriter w;
  w.set_metadata(std::string(checkpoint_metadata_key), json_text);
  // The writer borrows tensor bytes (add_view); everything borrowed lives until write().
  std::list<std::vector<std::pair<std::string, Tensor<T>>>> module_state;
  std::list<optim::OptimizerState<T>> optim_state;
  std::list<optim::OptimizerState<double>> sched_state;
  for (const auto& [name, m] : modules)
    for (const auto& [key, t] : module_state.emplace_back(m.tensors()))
      w.add_view(detail::part_entry(detail::module_prefix, name, key), t.shape(), t.span());
  for (const auto& [name, o] : optimizers)
    for (const auto& [key, t] : optim_state.emplace_back(o->state_dict()))
      w.add_view(detail::part_entry(detail::optim_prefix, name, key), t.shape(), t.span());
  for (const auto& [name, s] : schedulers)
    for (const auto& [key, t] : sched_state.emplace_back(s->template state_dict<double>()))
      w.add_view(detail::part_entry(detail::sched_prefix, name, key), t.shape(), t.span());
  for (const auto& [name, t] : tensors) w.add_view(std::string(detail::tensor_prefix) + name, t.shape(), t.span());
  for (const auto& [name, g] : generators) {
    const Generator::Snapshot s = g->snapshot();
    w.add(detail::part_entry(detail::rng_prefix, name, "state"), {4}, s.state);
    w.add(detail::part_entry(detail::rng_prefix, name, "has_spare_normal"), {}, std::array<bool, 1>{s.has_spare_normal});
    w.add(detail::part_entry(detail::rng_prefix, name, "spare_normal"), {}, std::array<double, 1>{s.spare_normal});
  }
  w.add(std::string(detail::step_entry), {}, std::array<std::int64_t, 1>{ckpt.step});
  w.write(path);
}

/// Reads a checkpoint's step and metadata (names and kinds of its parts included) without
/// loading anything (checks the metadata and the step entry only).
inline CheckpointInfo read_checkpoint_info(const std::filesystem::path& path) {
  return detail::read_checkpoint<double>(path, "read_checkpoint_info()", /*with_tensors=*/false).info;
}

/// Restores every target from the checkpoint at `path` and returns its step and metadata.
/// All or nothing (see the file comment); errors name the file.
template <std::floating_point T>
CheckpointInfo load_checkpoint(const std::filesystem::path& path, const CheckpointTargets<T>& targets) {
  constexpr std::string_view call = "load_checkpoint()";
  const std::string where = fec::detail::concat_message(call, ": ", detail::file_label(path));
  using Opt = optim::Optimizer<T>*;
  using Sched = optim::LrScheduler*;
  const auto modules = detail::merge_parts<ModuleRef<T>>(
      "module", where, detail::single_module, ".module",
      targets.module.defined() ? std::optional<ModuleRef<T>>(targets.module) : std::nullopt, targets.modules,
      [](const ModuleRef<T>& m) { return m.defined(); });
  const auto optimizers = detail::merge_parts<Opt>(
      "optimizer", where, detail::single_optimizer, ".optimizer",
      targets.optimizer ? std::optional<Opt>(targets.optimizer) : std::nullopt, targets.optimizers,
      detail::pointer_set<Opt>);
  const auto schedulers = detail::merge_parts<Sched>(
      "scheduler", where, detail::single_scheduler, ".scheduler",
      targets.scheduler ? std::optional<Sched>(targets.scheduler) : std::nullopt, targets.schedulers,
      detail::pointer_set<Sched>);
  const auto tensors = detail::merge_parts<Tensor<T>*>("tensor", where, "", "", std::nullopt, targets.tensors,
                                                       detail::pointer_set<Tensor<T>*>);
  const auto generators = detail::merge_parts<Generator*>("generator", where, "", "", std::nullopt,
                                                          targets.generators, detail::pointer_set<Generator*>);
  FEC_CHECK(!modules.empty(), ValueError, where, ": a module is required (.module or .modules)");

  detail::CheckpointContent<T> c = detail::read_checkpoint<T>(path, call);
  const CheckpointInfo& info = c.info;

  // Which parts the file holds against the targets given, by kind and name.
  std::vector<std::string> problems;
  auto match = [&](const char* kind, const auto& given, const std::vector<std::string>& stored,
                   auto stored_type, auto given_type) {
    for (const auto& [name, target] : given) {
      if (std::find(stored.begin(), stored.end(), name) == stored.end()) {
        problems.push_back(fec::detail::concat_message(kind, " '", name, "' was given but the checkpoint holds no ",
                                                       kind, " of that name (it holds: ", detail::join_names(stored),
                                                       ")"));
        continue;
      }
      const std::string have = stored_type(name), want = given_type(target);
      if (have != want)
        problems.push_back(fec::detail::concat_message(kind, " '", name, "': the checkpoint holds ", kind,
                                                       " state of ", have, ", the target is ", want));
    }
    if (!targets.strict) return;
    for (const auto& name : stored)
      if (std::none_of(given.begin(), given.end(), [&](const auto& t) { return t.first == name; })) {
        const std::string type = stored_type(name);
        problems.push_back(fec::detail::concat_message("the checkpoint holds ", kind, " '", name, "'",
                                                       type.empty() ? "" : " (" + type + ")",
                                                       " but no target of that name was given (strict = false skips it)"));
      }
  };
  auto untyped = [](const auto&) { return std::string(); };
  auto keys = [](const std::map<std::string, std::string>& m) {
    std::vector<std::string> out;
    out.reserve(m.size());
    for (const auto& [k, v] : m) out.push_back(k);
    return out;
  };
  match("module", modules, info.modules, untyped, untyped);
  match("optimizer", optimizers, keys(info.optimizers), [&](const std::string& n) { return info.optimizers.at(n); },
        [](Opt o) { return o->name(); });
  match("scheduler", schedulers, keys(info.schedulers), [&](const std::string& n) { return info.schedulers.at(n); },
        [](Sched s) { return std::string(s->name()); });
  match("tensor", tensors, info.tensors, untyped, untyped);
  match("generator", generators, info.generators, untyped, untyped);
  if (!problems.empty()) {
    std::string msg;
    for (const auto& p : problems) msg += "\n  " + p;
    fail<ValueError>(where, ": the checkpoint does not match the targets:", msg);
  }

  // Each load validates before it changes anything; a refusal undoes the earlier parts.
  detail::PartLoader loader(where);
  for (const auto& [name, module] : modules)
    loader.load(fec::detail::concat_message("module '", name, "'"),
                [&, &name = name, &module = module] { module.load_state_dict(c.modules.at(name)); },
                [module = module, old = module.state_dict()] { module.load_state_dict(old); });
  for (const auto& [name, opt] : optimizers)
    loader.load(fec::detail::concat_message("optimizer '", name, "'"),
                [&, &name = name, opt = opt] { opt->load_state_dict(c.optimizers.at(name)); },
                [opt = opt, old = opt->state_dict()] { opt->load_state_dict(old); });
  for (const auto& [name, sched] : schedulers)
    loader.load(fec::detail::concat_message("scheduler '", name, "'"),
                [&, &name = name, sched = sched] { sched->template load_state_dict<double>(c.schedulers.at(name)); },
                [sched = sched, old = sched->template state_dict<double>()] {
                  sched->template load_state_dict<double>(old);
                });
  // Nothing below can refuse.
  for (const auto& [name, t] : tensors) *t = std::move(c.tensors.at(name));
  for (const auto& [name, g] : generators) g->restore(c.generators.at(name));
  return info;
}

}  // namespace fec::io
