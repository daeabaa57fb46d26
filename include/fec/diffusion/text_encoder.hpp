// fec/diffusion/text_encoder.hpp: the small text encoder whose tokens condition the video
// U-Net by cross-attention (issue 12, "Text conditioning"; docs/diffusion.md).
//
// Tokenizer (WordTokenizer): word level over a fixed vocabulary. A prompt is lowercased
// (ASCII) and split at every character that is not a letter or a digit, so "Open the
// drawer." gives the words open, the, drawer. Ids: 0 = [pad], 1 = [null], 2 = [unk], then
// 3 + i for vocabulary word i. The default vocabulary (kitchen_vocabulary()) is every word
// of the kitchen task instructions (examples/kitchen/kitchen/tasks.hpp and REFERENCES.md
// section 4: evaluation strings and training variants); a word outside it becomes [unk].
// Word level rather than byte level: the prompts are short commands over a closed set of
// words, so a prompt is a handful of tokens (the longest kitchen instruction has 9 words)
// instead of ~40 bytes, which keeps cross-attention cheap. The vocabulary's order fixes the
// ids, so it is only ever appended to.
//
// Empty prompts (no words): EmptyPrompt::null_token (the default) encodes them as the single
// [null] token, the same as a dropped prompt; EmptyPrompt::error refuses them with a
// ValueError naming the prompt's index. Prompt dropout for classifier-free guidance is
// explicit: the `drop` flags (prompt_dropout() draws them) replace a prompt by [null]
// whichever EmptyPrompt says, so the unconditional branch of guidance is
// encode(prompts, all true).
//
// Encoder (TextEncoder): token embedding [vocab + 3, dim] + learned position embedding
// [max_length, dim], `layers` pre-LN transformer layers (x += MHA(LN(x)) with the padding
// masked out of the keys; x += Linear(GELU(Linear(LN(x))))), a final LayerNorm. A batch is
// padded to its longest prompt; the output is tokens [N, L, dim] and the key padding mask
// [N, L] (true = padding) that cross-attention uses.
//
// State names: token_embedding.weight, position_embedding.weight,
// layers.{i}.norm1.*, layers.{i}.attn.{in_proj_weight, in_proj_bias, out_proj.*},
// layers.{i}.norm2.*, layers.{i}.ff.fc1.*, layers.{i}.ff.fc2.*, final_norm.*.
#pragma once

#include <cctype>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "fec/core/random.hpp"
#include "fec/nn/attention.hpp"
#include "fec/nn/embedding.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/arithmetic.hpp"
#include "fec/ops/pointwise.hpp"

namespace fec::diffusion {

/// Every word of the kitchen's task instructions, in a fixed order (ids depend on it:
/// append, never reorder).
inline std::vector<std::string> kitchen_vocabulary() {
  return {"the",   "to",     "pull",  "push",  "handle", "open",    "close",  "drawer", "use",
          "switch", "turn",  "on",    "off",   "light",  "bulb",    "press",  "button", "led",
          "slide",  "block", "that",  "it",    "falls",  "into",    "sliding", "door",  "left",
          "side",   "move",  "up",    "down",  "yellow", "green",   "cabinet", "right"};
}

/// What an empty prompt (one with no words) means.
enum class EmptyPrompt {
  null_token,  ///< the [null] token, as a dropped prompt
  error,       ///< a ValueError
};

/// Token ids of a batch, padded to its longest prompt.
struct TextTokens {
  index_t batch = 0;
  index_t length = 0;
  std::vector<index_t> ids;   ///< [batch, length], row-major
  std::vector<bool> padding;  ///< [batch, length]; true where ids is [pad]
};

/// Word-level tokenizer over a fixed vocabulary (see the file comment).
class WordTokenizer {
 public:
  static constexpr index_t kPad = 0, kNull = 1, kUnk = 2, kFirstWord = 3;

  WordTokenizer() : WordTokenizer(kitchen_vocabulary()) {}
  explicit WordTokenizer(std::vector<std::string> vocabulary) : vocabulary_(std::move(vocabulary)) {
    for (std::size_t i = 0; i < vocabulary_.size(); ++i) {
      const std::string& w = vocabulary_[i];
      FEC_CHECK(!w.empty() && words(w).size() == 1 && words(w)[0] == w, ValueError,
                "WordTokenizer(): vocabulary word ", i, " '", w,
                "' must be one lowercase word of letters and digits");
      FEC_CHECK(index_.emplace(w, kFirstWord + static_cast<index_t>(i)).second, ValueError,
                "WordTokenizer(): vocabulary word '", w, "' appears twice");
    }
  }

  /// Vocabulary size including the three special tokens.
  index_t size() const { return kFirstWord + static_cast<index_t>(vocabulary_.size()); }
  const std::vector<std::string>& vocabulary() const { return vocabulary_; }

  /// The lowercased words of a prompt (split at every non-alphanumeric character).
  static std::vector<std::string> words(std::string_view prompt) {
    std::vector<std::string> out;
    std::string cur;
    for (char ch : prompt) {
      const auto u = static_cast<unsigned char>(ch);
      if (std::isalnum(u)) {
        cur.push_back(static_cast<char>(std::tolower(u)));
      } else if (!cur.empty()) {
        out.push_back(std::move(cur));
        cur.clear();
      }
    }
    if (!cur.empty()) out.push_back(std::move(cur));
    return out;
  }

  /// Ids of one prompt's words ([unk] for unknown ones); empty for a prompt with no words.
  std::vector<index_t> encode_words(std::string_view prompt) const {
    std::vector<index_t> ids;
    for (const std::string& w : words(prompt)) {
      const auto it = index_.find(w);
      ids.push_back(it == index_.end() ? kUnk : it->second);
    }
    return ids;
  }

 private:
  std::vector<std::string> vocabulary_;
  std::unordered_map<std::string, index_t> index_;
};

/// Draws prompt-dropout flags: each true with probability p (from gen, one draw per prompt).
inline std::vector<bool> prompt_dropout(index_t n, double p, Generator& gen) {
  FEC_CHECK(n >= 0, ValueError, "prompt_dropout(): n must be >= 0, got ", n);
  FEC_CHECK(p >= 0.0 && p <= 1.0, ValueError, "prompt_dropout(): p must be in [0, 1], got ", p);
  std::vector<bool> drop(static_cast<std::size_t>(n));
  for (index_t i = 0; i < n; ++i) drop[static_cast<std::size_t>(i)] = gen.uniform01() < p;
  return drop;
}

struct TextEncoderOptions {
  std::vector<std::string> vocabulary = kitchen_vocabulary();
  index_t max_length = 16;  ///< tokens per prompt (the position table's size)
  index_t dim = 64;         ///< token width d
  index_t heads = 4;        ///< attention heads; must divide dim
  index_t layers = 2;       ///< transformer layers (0: embeddings and the final LayerNorm only)
  index_t ff_mult = 4;      ///< feed-forward hidden width = ff_mult * dim
  EmptyPrompt empty_prompt = EmptyPrompt::null_token;
};

/// Encoded text: tokens [N, L, d] and their key padding mask [N, L] (padding blocked).
template <std::floating_point T>
struct TextContext {
  Var<T> tokens;
  AttentionMask<T> padding;
  index_t batch() const { return tokens.defined() ? tokens.size(0) : 0; }
};

namespace detail {

/// Linear -> GELU -> Linear (names fc1, fc2).
template <std::floating_point T>
class FeedForward : public nn::Module {
 public:
  FeedForward() = default;
  FeedForward(index_t dim, index_t hidden, Generator& gen)
      : fc1_({.in = dim, .out = hidden}, gen), fc2_({.in = hidden, .out = dim}, gen) {}
  Var<T> forward(const Var<T>& x) const { return fc2_(gelu(fc1_(x))); }
  void visit(nn::Visitor<T>& v) {
    v.module("fc1", fc1_);
    v.module("fc2", fc2_);
  }

 private:
  nn::Linear<T> fc1_, fc2_;
};

/// Pre-LN transformer encoder layer.
template <std::floating_point T>
class TextLayer : public nn::Module {
 public:
  TextLayer() = default;
  TextLayer(index_t dim, index_t heads, index_t ff_mult, Generator& gen)
      : norm1_(dim), attn_({.embed_dim = dim, .num_heads = heads, .batch_first = true}, gen), norm2_(dim),
        ff_(dim, ff_mult * dim, gen) {}
  Var<T> forward(const Var<T>& x, const AttentionMask<T>& padding) const {
    const Var<T> h = norm1_(x);
    const Var<T> y = x + attn_.forward(h, h, h, nullptr, &padding);
    return y + ff_.forward(norm2_(y));
  }
  void visit(nn::Visitor<T>& v) {
    v.module("norm1", norm1_);
    v.module("attn", attn_);
    v.module("norm2", norm2_);
    v.module("ff", ff_);
  }

 private:
  nn::LayerNorm<T> norm1_;
  nn::MultiheadAttention<T> attn_;
  nn::LayerNorm<T> norm2_;
  FeedForward<T> ff_;
};

}  // namespace detail

/// The prompt encoder (see the file comment).
template <std::floating_point T = float>
class TextEncoder : public nn::Module {
 public:
  using Options = TextEncoderOptions;

  TextEncoder() = default;
  TextEncoder(const Options& o, Generator& gen) : o_(o), tokenizer_(o.vocabulary) {
    constexpr const char* call = "TextEncoder()";
    FEC_CHECK(o.max_length >= 1, ValueError, call, ": max_length must be >= 1, got ", o.max_length);
    FEC_CHECK(o.dim >= 1 && o.heads >= 1 && o.dim % o.heads == 0, ValueError, call,
              ": heads must be >= 1 and divide dim, got dim=", o.dim, " heads=", o.heads);
    FEC_CHECK(o.layers >= 0 && o.ff_mult >= 1, ValueError, call, ": layers must be >= 0 and ff_mult >= 1, got layers=",
              o.layers, " ff_mult=", o.ff_mult);
    token_embedding_ = nn::Embedding<T>({.num_embeddings = tokenizer_.size(), .dim = o.dim}, gen);
    position_embedding_ = nn::Embedding<T>({.num_embeddings = o.max_length, .dim = o.dim}, gen);
    for (index_t i = 0; i < o.layers; ++i) layers_.emplace_back(o.dim, o.heads, o.ff_mult, gen);
    final_norm_ = nn::LayerNorm<T>(o.dim);
  }

  const Options& options() const { return o_; }
  const WordTokenizer& tokenizer() const { return tokenizer_; }

  /// Token ids of a batch; drop[i] (when given) replaces prompt i by [null].
  TextTokens tokenize(const std::vector<std::string>& prompts, const std::vector<bool>& drop = {}) const {
    constexpr const char* call = "TextEncoder::tokenize()";
    FEC_CHECK(!prompts.empty(), ValueError, call, ": needs at least one prompt");
    FEC_CHECK(drop.empty() || drop.size() == prompts.size(), ValueError, call, ": ", drop.size(),
              " dropout flags for ", prompts.size(), " prompts");
    std::vector<std::vector<index_t>> rows;
    index_t length = 1;
    for (std::size_t i = 0; i < prompts.size(); ++i) {
      std::vector<index_t> ids;
      const bool dropped = !drop.empty() && drop[i];
      if (!dropped) ids = tokenizer_.encode_words(prompts[i]);
      if (ids.empty()) {
        FEC_CHECK(dropped || o_.empty_prompt != EmptyPrompt::error, ValueError, call,
                  ": prompt ", i, " is empty ('", prompts[i],
                  "') and this encoder requires one (empty_prompt = error)");
        ids = {WordTokenizer::kNull};
      }
      FEC_CHECK(static_cast<index_t>(ids.size()) <= o_.max_length, ValueError, call, ": prompt ", i, " has ",
                ids.size(), " words, more than max_length=", o_.max_length, ": '", prompts[i], "'");
      length = std::max(length, static_cast<index_t>(ids.size()));
      rows.push_back(std::move(ids));
    }
    TextTokens t;
    t.batch = static_cast<index_t>(prompts.size());
    t.length = length;
    t.ids.assign(static_cast<std::size_t>(t.batch * length), WordTokenizer::kPad);
    t.padding.assign(t.ids.size(), true);
    for (std::size_t i = 0; i < rows.size(); ++i)
      for (std::size_t j = 0; j < rows[i].size(); ++j) {
        t.ids[i * static_cast<std::size_t>(length) + j] = rows[i][j];
        t.padding[i * static_cast<std::size_t>(length) + j] = false;
      }
    return t;
  }

  /// Tokens [N, L, dim] and the padding mask of tokenize(prompts, drop).
  TextContext<T> encode(const std::vector<std::string>& prompts, const std::vector<bool>& drop = {}) const {
    return forward(tokenize(prompts, drop));
  }

  TextContext<T> forward(const TextTokens& t) const {
    constexpr const char* call = "TextEncoder::forward()";
    FEC_CHECK(t.batch >= 1 && t.length >= 1 && t.length <= o_.max_length &&
                  static_cast<index_t>(t.ids.size()) == t.batch * t.length && t.padding.size() == t.ids.size(),
              ShapeError, call, ": tokens of batch ", t.batch, " and length ", t.length, " (max_length ",
              o_.max_length, ") do not match their ", t.ids.size(), " ids and ", t.padding.size(), " padding flags");
    std::vector<index_t> pos(t.ids.size());
    for (std::size_t k = 0; k < pos.size(); ++k) pos[k] = static_cast<index_t>(k) % t.length;
    Var<T> x = token_embedding_(t.ids, {t.batch, t.length}) + position_embedding_(pos, {t.batch, t.length});
    AttentionMask<T> mask = AttentionMask<T>::blocked(t.padding, {t.batch, t.length});
    for (const auto& layer : layers_) x = layer.forward(x, mask);
    return {final_norm_(x), std::move(mask)};
  }

  void visit(nn::Visitor<T>& v) {
    v.module("token_embedding", token_embedding_);
    v.module("position_embedding", position_embedding_);
    for (std::size_t i = 0; i < layers_.size(); ++i) v.module("layers." + std::to_string(i), layers_[i]);
    v.module("final_norm", final_norm_);
  }

 private:
  Options o_;
  WordTokenizer tokenizer_;
  nn::Embedding<T> token_embedding_, position_embedding_;
  std::vector<detail::TextLayer<T>> layers_;
  nn::LayerNorm<T> final_norm_;
};

}  // namespace fec::diffusion
