// fec/rl/replay_buffer.hpp: a preallocated ring of transitions made of named float fields.
//
//   rl::ReplayBuffer<float> buf(150000, {{"obs", {3}}, {"action", {1}}, {"reward", {1}},
//                                        {"next_obs", {3}}, {"terminated", {1}}});
//   buf.add({obs, action, reward, next_obs, terminated});   // spans, in field order
//   buf.sample(gen, out);                                    // out[k]: [batch, field shape...]
//
// Each field is one tensor [capacity, shape...] allocated by the constructor; add() writes a
// row in place (the oldest row once full), sample() draws row indices uniformly with
// replacement (gen.integer(0, size - 1), one draw per row, in order: the same generator state
// gives the same batch) and gathers them into caller-owned tensors. Neither allocates.
// Images are never stored here: store features. Every value added must be finite (a NaN
// reward would poison every TD target that samples it), checked before the row is written.
// Checkpoints: add_to() puts the stored rows under tensor names "<prefix>.<field>" and the
// ring counters into the metadata; add_targets() + restore() read them back.
#pragma once

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/random.hpp"
#include "fec/core/shape.hpp"
#include "fec/core/tensor.hpp"
#include "fec/io/checkpoint.hpp"

namespace fec::rl {

/// One field of a transition: a name and the shape of one value (e.g. {"obs", {3}}).
struct ReplayField {
  std::string name;
  Shape shape;
};

template <std::floating_point T = float>
class ReplayBuffer {
 public:
  ReplayBuffer(index_t capacity, std::vector<ReplayField> fields) : capacity_(capacity), fields_(std::move(fields)) {
    FEC_CHECK(capacity >= 1, ValueError, "ReplayBuffer::ReplayBuffer(): capacity must be >= 1, got ", capacity);
    FEC_CHECK(!fields_.empty(), ValueError, "ReplayBuffer::ReplayBuffer(): at least one field is required");
    for (std::size_t i = 0; i < fields_.size(); ++i) {
      const ReplayField& f = fields_[i];
      FEC_CHECK(!f.name.empty() && f.name.find('/') == std::string::npos, ValueError,
                "ReplayBuffer::ReplayBuffer(): field ", i, " needs a non-empty name without '/', got '", f.name, "'");
      for (std::size_t j = 0; j < i; ++j)
        FEC_CHECK(fields_[j].name != f.name, ValueError, "ReplayBuffer::ReplayBuffer(): field name '", f.name,
                  "' given twice");
      for (index_t d : f.shape)
        FEC_CHECK(d >= 1, ShapeError, "ReplayBuffer::ReplayBuffer(): field '", f.name,
                  "' needs positive sizes, got ", to_string(f.shape));
      Shape s = f.shape;
      s.insert(s.begin(), capacity);
      storage_.push_back(Tensor<T>::zeros(s));
      row_numel_.push_back(checked_numel(f.shape, "ReplayBuffer::ReplayBuffer()"));
    }
  }

  index_t capacity() const { return capacity_; }
  /// Transitions stored (at most capacity).
  index_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  /// The row the next add() writes.
  index_t position() const { return pos_; }
  std::size_t num_fields() const { return fields_.size(); }
  const std::vector<ReplayField>& fields() const { return fields_; }
  /// Index of a field by name (ValueError naming the fields when absent).
  std::size_t field_index(std::string_view name) const {
    for (std::size_t i = 0; i < fields_.size(); ++i)
      if (fields_[i].name == name) return i;
    fail<ValueError>("ReplayBuffer::field_index(): no field '", name, "' (fields: ", field_names(), ")");
  }
  /// The storage of one field, [capacity, shape...]; rows [0, size) are valid.
  const Tensor<T>& storage(std::size_t field) const { return storage_.at(field); }

  /// Appends one transition: one span per field, in field order, each of the field's numel.
  void add(std::span<const std::span<const T>> values) {
    FEC_CHECK(values.size() == fields_.size(), ValueError, "ReplayBuffer::add(): expected ", fields_.size(),
              " values (", field_names(), "), got ", values.size());
    for (std::size_t k = 0; k < fields_.size(); ++k) {
      FEC_CHECK(static_cast<index_t>(values[k].size()) == row_numel_[k], ShapeError, "ReplayBuffer::add(): field '",
                fields_[k].name, "' of shape ", to_string(fields_[k].shape), " needs ", row_numel_[k],
                " values, got ", values[k].size());
      for (std::size_t i = 0; i < values[k].size(); ++i)
        FEC_CHECK(std::isfinite(values[k][i]), ValueError, "ReplayBuffer::add(): field '", fields_[k].name,
                  "' value ", i, " is ", values[k][i], " (every stored value must be finite)");
    }
    for (std::size_t k = 0; k < fields_.size(); ++k) {
      T* dst = storage_[k].data() + pos_ * row_numel_[k];
      std::copy(values[k].begin(), values[k].end(), dst);
    }
    pos_ = (pos_ + 1) % capacity_;
    if (size_ < capacity_) ++size_;
  }
  void add(std::initializer_list<std::span<const T>> values) {
    add(std::span<const std::span<const T>>(values.begin(), values.size()));
  }

  /// Makes tensors for sample(): out[k] of shape [batch, field k's shape...].
  std::vector<Tensor<T>> make_batch(index_t batch) const {
    FEC_CHECK(batch >= 1, ValueError, "ReplayBuffer::make_batch(): batch must be >= 1, got ", batch);
    std::vector<Tensor<T>> out;
    for (const ReplayField& f : fields_) {
      Shape s = f.shape;
      s.insert(s.begin(), batch);
      out.push_back(Tensor<T>::empty(s));
    }
    return out;
  }

  /// Fills out[k] ([batch, field k's shape...], every field, same batch) with rows drawn
  /// uniformly with replacement; the batch size is out[0].size(0), at most size().
  void sample(Generator& gen, std::span<Tensor<T>> out) {
    constexpr const char* call = "ReplayBuffer::sample()";
    FEC_CHECK(out.size() == fields_.size(), ValueError, call, ": expected ", fields_.size(), " output tensors (",
              field_names(), "), got ", out.size());
    FEC_CHECK(out[0].defined() && out[0].dim() >= 1, ShapeError, call,
              ": output tensors must be defined, of shape [batch, ...]");
    const index_t batch = out[0].size(0);
    FEC_CHECK(batch >= 1 && batch <= size_, ValueError, call, ": a batch of ", batch, " from a buffer holding ",
              size_, " transitions (capacity ", capacity_, "); sample at most size() rows");
    for (std::size_t k = 0; k < fields_.size(); ++k) {
      const bool ok = out[k].defined() && out[k].dim() == static_cast<index_t>(fields_[k].shape.size()) + 1 &&
                      out[k].size(0) == batch && out[k].numel() == batch * row_numel_[k] &&
                      [&] {
                        for (std::size_t d = 0; d < fields_[k].shape.size(); ++d)
                          if (out[k].size(static_cast<index_t>(d) + 1) != fields_[k].shape[d]) return false;
                        return true;
                      }();
      FEC_CHECK(ok, ShapeError, call, ": output ", k, " (field '", fields_[k].name, "') must have shape [", batch,
                ", ", to_string(fields_[k].shape), "...], got ",
                out[k].defined() ? to_string(out[k].shape()) : std::string("undefined"));
    }
    for (index_t b = 0; b < batch; ++b) {
      const index_t row = gen.integer(0, size_ - 1);
      for (std::size_t k = 0; k < fields_.size(); ++k) {
        const index_t n = row_numel_[k];
        const T* src = storage_[k].data() + row * n;
        std::copy(src, src + n, out[k].data() + b * n);
      }
    }
    for (auto& t : out) t.mark_modified();
  }
  void sample(Generator& gen, std::vector<Tensor<T>>& out) { sample(gen, std::span<Tensor<T>>(out)); }

  /// Drops every transition (the storage stays).
  void clear() { size_ = pos_ = 0; }

  /// Adds the stored rows ("<prefix>.<field>", [size, shape...]) and the counters
  /// (metadata["<prefix>"]) to a checkpoint. The tensors share this buffer's storage: save
  /// before the next add().
  void add_to(io::Checkpoint<T>& ckpt, const std::string& prefix = "replay") const {
    FEC_CHECK(!empty(), ValueError, "ReplayBuffer::add_to(): the buffer is empty; nothing to checkpoint");
    for (std::size_t k = 0; k < fields_.size(); ++k)
      ckpt.tensors.emplace_back(prefix + "." + fields_[k].name, storage_[k].narrow0(0, size_));
    nlohmann::json fields = nlohmann::json::array();
    for (const ReplayField& f : fields_) fields.push_back({{"name", f.name}, {"shape", shape_vector(f.shape)}});
    if (!ckpt.metadata.is_object()) ckpt.metadata = nlohmann::json::object();
    ckpt.metadata[prefix] = {{"capacity", capacity_}, {"size", size_}, {"position", pos_}, {"fields", fields}};
  }
  /// Registers where load_checkpoint puts this buffer's tensors (staging: the buffer itself
  /// changes only in restore()).
  void add_targets(io::CheckpointTargets<T>& targets, const std::string& prefix = "replay") {
    staging_.assign(fields_.size(), Tensor<T>());
    for (std::size_t k = 0; k < fields_.size(); ++k)
      targets.tensors.emplace_back(prefix + "." + fields_[k].name, &staging_[k]);
  }
  /// After load_checkpoint(): checks the loaded rows and counters against this buffer and
  /// copies them in (ValueError and no change on a mismatch).
  void restore(const io::CheckpointInfo& info, const std::string& prefix = "replay") {
    constexpr const char* call = "ReplayBuffer::restore()";
    FEC_CHECK(staging_.size() == fields_.size(), ValueError, call,
              ": call add_targets() and load_checkpoint() first");
    FEC_CHECK(info.metadata.is_object() && info.metadata.contains(prefix), ValueError, call,
              ": the checkpoint's metadata has no '", prefix, "' entry");
    const nlohmann::json& m = info.metadata.at(prefix);
    const index_t cap = m.at("capacity").get<index_t>(), size = m.at("size").get<index_t>(),
                  pos = m.at("position").get<index_t>();
    FEC_CHECK(cap == capacity_, ValueError, call, ": the checkpoint's buffer has capacity ", cap, ", this one ",
              capacity_);
    FEC_CHECK(size >= 1 && size <= cap && pos >= 0 && pos < cap && (size == cap || pos == size), ValueError, call,
              ": inconsistent counters size ", size, ", position ", pos, " for capacity ", cap);
    for (std::size_t k = 0; k < fields_.size(); ++k) {
      Shape s = fields_[k].shape;
      s.insert(s.begin(), size);
      FEC_CHECK(staging_[k].defined() && staging_[k].shape() == s, ShapeError, call, ": field '", fields_[k].name,
                "' expected ", to_string(s), ", the checkpoint holds ",
                staging_[k].defined() ? to_string(staging_[k].shape()) : std::string("nothing"));
    }
    for (std::size_t k = 0; k < fields_.size(); ++k) {
      Tensor<T> rows = storage_[k].narrow0(0, size);
      rows.copy_(staging_[k]);
    }
    size_ = size;
    pos_ = pos;
    staging_.clear();
  }

 private:
  std::string field_names() const {
    std::string s;
    for (std::size_t i = 0; i < fields_.size(); ++i) s += (i ? ", " : "") + fields_[i].name;
    return s;
  }
  static std::vector<index_t> shape_vector(const Shape& s) { return std::vector<index_t>(s.begin(), s.end()); }

  index_t capacity_;
  std::vector<ReplayField> fields_;
  std::vector<Tensor<T>> storage_;
  std::vector<index_t> row_numel_;
  std::vector<Tensor<T>> staging_;
  index_t size_ = 0, pos_ = 0;
};

}  // namespace fec::rl
