// fec/io/safetensors.hpp: read and write the safetensors format (huggingface/safetensors),
// the weight format PyTorch models travel in.
//
// Layout: 8 bytes little-endian u64 N, then N bytes of UTF-8 JSON header
//   {"__metadata__": {"key": "value", ...},                       (optional)
//    "name": {"dtype": "F32", "shape": [2, 3], "data_offsets": [begin, end]}, ...}
// then the data buffer; offsets are relative to the start of the data buffer, data is
// little-endian and row-major. Validation follows the reference reader
// (safetensors/src/tensor.rs, SafeTensors::read_metadata and Metadata::validate):
// N <= 100,000,000; 8 + N within the file; entries sorted by offset must be contiguous
// from 0 (no gap, no overlap), each span must hold exactly numel * dtype size bytes
// (overflow-checked), and the last must end exactly at the end of the file. As the
// reference's JSON parser (serde) does, a key given twice in any object (a tensor name, a
// field of an entry, a "__metadata__" key) and a UTF-8 byte-order mark before the JSON are
// refused. On top of the reference: nesting deeper than a header needs, BOOL bytes other
// than 0/1, and shapes whose non-zero sizes multiply past 2^63 - 1 (even when a zero size
// makes the entry empty, e.g. [2^62, 2, 0]: no int64 stride or size of it may overflow)
// are rejected. Every check runs before any tensor byte is read.
//
// Errors: IoError when the file cannot be opened or read or is cut short (shorter than 8
// bytes, header or data running past the end), ParseError for a header that does not
// parse or validate. Each message names the file and, where there is one, the entry.
//
// The writer lays data out as the reference writer does (sorted by dtype, larger
// alignment first, then by name; header padded with spaces to a multiple of 8 bytes), so
// every tensor starts 8-byte aligned relative to the file; it writes through atomic_write.
//
// For the Tensor layer: SafetensorsFile::read_into(name, span) fills caller-owned storage
// with one read (a memcpy for in-memory files) when the stored dtype is the span's type,
// and SafetensorsWriter::add_view borrows a tensor's bytes, so neither direction copies a
// tensor more than once.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <ranges>
#include <span>
#include <string>
#include <string_view>
#include <system_error>
#include <tuple>
#include <type_traits>
#include <unordered_set>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"
#include "fec/core/shape.hpp"
#include "fec/io/atomic_file.hpp"
#include "fec/io/dtype.hpp"

namespace fec::io {

/// The reference's limit on the JSON header length N (bytes).
inline constexpr std::uint64_t safetensors_max_header_size = 100'000'000;

/// One tensor in a safetensors file.
struct SafetensorsEntry {
  std::string name;
  Dtype dtype = Dtype::f32;
  Shape shape;
  std::uint64_t begin = 0;  ///< data_offsets[0], relative to the start of the data buffer
  std::uint64_t end = 0;    ///< data_offsets[1]

  /// Element count (1 for a scalar, shape []). Entries of a SafetensorsFile were checked
  /// when the header was parsed (see detail::file_numel); for a hand-made entry whose
  /// shape has more than 2^63 - 1 elements this throws ValueError.
  std::int64_t numel() const;
  std::uint64_t byte_size() const { return end - begin; }
};

namespace detail {

inline std::string shape_text(const Shape& shape) { return fec::to_string(shape); }

// a * b, or nullopt on u64 overflow.
inline std::optional<std::uint64_t> checked_mul(std::uint64_t a, std::uint64_t b) {
  if (a != 0 && b > std::numeric_limits<std::uint64_t>::max() / a) return std::nullopt;
  return a * b;
}

// The one place where a shape that comes from outside (a file's header, a writer's caller)
// becomes an element count; every reader and writer goes through it. A shape is refused
// when the product of its non-zero sizes exceeds 2^63 - 1, even when a zero makes the
// element count 0 ([2^62, 2, 0]): any partial product of such a shape (row-major strides,
// a size computed in another order) would overflow int64, so it must not reach a Tensor.
// fec::checked_numel does the arithmetic; its ValueError becomes an E naming `where`
// (ParseError for a file, ValueError for the writer).
template <class E>
std::int64_t file_numel(const Shape& shape, std::string_view where) {
  Shape nonzero;
  bool any_zero = false;
  for (index_t s : shape) {
    FEC_CHECK(s >= 0, E, where, ": negative size in shape ", shape_text(shape));
    if (s == 0) any_zero = true; else nonzero.push_back(s);
  }
  const std::string call(where);
  index_t n = 0;
  try {
    n = fec::checked_numel(nonzero, call.c_str());
  } catch (const ValueError&) {
    fail<E>(where, ": shape ", shape_text(shape), " overflows a 64-bit element count (the product of its ",
            "non-zero sizes exceeds 2^63 - 1)");
  }
  return any_zero ? 0 : n;
}

// Bytes for `numel` elements of `dtype`, or nullopt on u64 overflow (as the reference's
// Metadata::validate: the element count first, then times the element size).
inline std::optional<std::uint64_t> byte_count(Dtype dtype, std::int64_t numel) {
  return checked_mul(static_cast<std::uint64_t>(numel), dtype_size(dtype));
}

using fec::detail::concat_message;

inline std::string quote_name(std::string_view s) { return concat_message('\'', s, '\''); }

struct SafetensorsHeader {
  std::vector<SafetensorsEntry> entries;  // sorted by name
  std::map<std::string, std::string> metadata;
};

// A JSON array of non-negative integers (each <= max), or a ParseError naming `what`.
inline std::vector<std::uint64_t> unsigned_array(const nlohmann::json& j, std::string_view where,
                                                 std::string_view what, std::uint64_t max) {
  FEC_CHECK(j.is_array(), ParseError, where, ": \"", what, "\" must be an array, got ", j.dump());
  std::vector<std::uint64_t> out;
  out.reserve(j.size());
  for (const auto& v : j) {
    FEC_CHECK(v.is_number_unsigned() && v.get<std::uint64_t>() <= max, ParseError, where, ": \"",
              what, "\" must hold non-negative integers up to ", max, ", got ", j.dump());
    out.push_back(v.get<std::uint64_t>());
  }
  return out;
}

inline SafetensorsEntry parse_entry(const std::string& name, const nlohmann::json& info,
                                    std::string_view file) {
  const std::string where = concat_message(file, ": entry ", quote_name(name));
  FEC_CHECK(info.is_object(), ParseError, where, ": expected an object with dtype, shape and "
            "data_offsets, got ", info.dump());
  for (const char* key : {"dtype", "shape", "data_offsets"})
    FEC_CHECK(info.contains(key), ParseError, where, ": missing \"", key, "\"");
  const auto& jd = info["dtype"];
  FEC_CHECK(jd.is_string(), ParseError, where, ": \"dtype\" must be a string, got ", jd.dump());
  const auto dtype = dtype_from_name(jd.get_ref<const std::string&>());
  FEC_CHECK(dtype.has_value(), ParseError, where, ": unknown dtype ", jd.dump(),
            " (known: BOOL U8 I8 I16 U16 F16 BF16 I32 U32 F32 F64 I64 U64)");

  SafetensorsEntry e;
  e.name = name;
  e.dtype = *dtype;
  for (std::uint64_t s : unsigned_array(info["shape"], where, "shape",
                                        static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())))
    e.shape.push_back(static_cast<index_t>(s));
  const std::int64_t numel = file_numel<ParseError>(e.shape, where);
  const auto offsets = unsigned_array(info["data_offsets"], where, "data_offsets",
                                      std::numeric_limits<std::uint64_t>::max());
  FEC_CHECK(offsets.size() == 2, ParseError, where, ": \"data_offsets\" must be [begin, end], got ",
            info["data_offsets"].dump());
  e.begin = offsets[0];
  e.end = offsets[1];
  FEC_CHECK(e.begin <= e.end, ParseError, where, ": data_offsets [", e.begin, ", ", e.end,
            "] end before they begin");
  const auto need = byte_count(e.dtype, numel);
  FEC_CHECK(need.has_value(), ParseError, where, ": shape ", shape_text(e.shape), " of ",
            dtype_name(e.dtype), " overflows a 64-bit byte count");
  FEC_CHECK(*need == e.byte_size(), ParseError, where, ": shape ", shape_text(e.shape), " of ",
            dtype_name(e.dtype), " needs ", *need, " bytes but data_offsets [", e.begin, ", ", e.end,
            "] hold ", e.byte_size());
  return e;
}

// Parses and validates the header against a data buffer of `data_size` bytes. `file`
// names the source in messages.
inline SafetensorsHeader parse_header(std::string_view text, std::uint64_t data_size,
                                      std::string_view file) {
  using nlohmann::json;
  // A UTF-8 byte-order mark is not JSON: serde_json (the reference's parser) refuses it,
  // nlohmann would skip it.
  FEC_CHECK(!text.starts_with("\xEF\xBB\xBF"), ParseError, file,
            ": header starts with a UTF-8 byte-order mark (EF BB BF); safetensors headers are plain JSON");
  // nlohmann's lexer takes a NUL byte for the end of input and would ignore what follows;
  // JSON text never contains a raw NUL, so refuse it outright.
  const auto nul = text.find('\0');
  FEC_CHECK(nul == std::string_view::npos, ParseError, file, ": header is not valid JSON: NUL byte at header offset ",
            nul);
  // The parser callback sees every key before nlohmann stores it (and a repeated key
  // would silently replace the first), so duplicates are caught here, in every object:
  // top-level names, the fields of an entry and the keys of "__metadata__" (the reference,
  // serde, refuses all three). Top-level keys arrive at depth 1; a valid header never opens
  // a container deeper than depth 2 (an entry's shape array), so deeper nesting is refused.
  std::vector<std::unordered_set<std::string>> keys;  // one set per open object
  std::string top_key;                                // the top-level key whose value is open
  const json::parser_callback_t guard = [&](int depth, json::parse_event_t event, json& parsed) {
    switch (event) {
      case json::parse_event_t::object_start:
      case json::parse_event_t::array_start:
        if (depth > 2) fail<ParseError>(file, ": header JSON nests deeper than a safetensors header can");
        if (event == json::parse_event_t::object_start) keys.emplace_back();
        break;
      case json::parse_event_t::object_end:
        if (!keys.empty()) keys.pop_back();
        break;
      case json::parse_event_t::key: {
        const std::string& key = parsed.get_ref<const std::string&>();
        const bool fresh = keys.empty() || keys.back().insert(key).second;
        if (depth == 1) {
          FEC_CHECK(fresh, ParseError, file, ": entry ", quote_name(key), " appears twice in the header");
          top_key = key;
        } else if (top_key == "__metadata__") {
          FEC_CHECK(fresh, ParseError, file, ": \"__metadata__\" key ", quote_name(key), " appears twice");
        } else {
          FEC_CHECK(fresh, ParseError, file, ": entry ", quote_name(top_key), ": field \"", key,
                    "\" appears twice");
        }
        break;
      }
      default:
        break;
    }
    return true;
  };
  json root;
  try {
    root = json::parse(text.begin(), text.end(), guard);
  } catch (const json::exception& ex) {
    fail<ParseError>(file, ": header is not valid JSON: ", ex.what());
  }
  FEC_CHECK(root.is_object(), ParseError, file, ": header must be a JSON object, got a ",
            root.type_name());

  SafetensorsHeader h;
  for (const auto& [key, value] : root.items()) {
    if (key == "__metadata__") {
      if (value.is_null()) continue;
      FEC_CHECK(value.is_object(), ParseError, file, ": \"__metadata__\" must be an object of "
                "strings, got ", value.dump());
      for (const auto& [mk, mv] : value.items()) {
        FEC_CHECK(mv.is_string(), ParseError, file, ": \"__metadata__\" value of ", quote_name(mk),
                  " must be a string, got ", mv.dump());
        h.metadata.emplace(mk, mv.get<std::string>());
      }
      continue;
    }
    h.entries.push_back(parse_entry(key, value, file));
  }

  // Contiguity in offset order (ties by end, then name, for a deterministic message).
  std::vector<const SafetensorsEntry*> by_offset;
  for (const auto& e : h.entries) by_offset.push_back(&e);
  std::sort(by_offset.begin(), by_offset.end(), [](const auto* a, const auto* b) {
    return std::tie(a->begin, a->end, a->name) < std::tie(b->begin, b->end, b->name);
  });
  std::uint64_t expected = 0;
  const SafetensorsEntry* prev = nullptr;
  auto after = [&] {  // only formatted when a check fails
    return prev ? concat_message("entry ", quote_name(prev->name), " [", prev->begin, ", ", prev->end, "]")
                : std::string("the start of the data buffer");
  };
  for (const auto* e : by_offset) {
    FEC_CHECK(e->begin >= expected, ParseError, file, ": entry ", quote_name(e->name), " data_offsets [",
              e->begin, ", ", e->end, "] overlap ", after());
    FEC_CHECK(e->begin == expected, ParseError, file, ": entry ", quote_name(e->name), " data_offsets [",
              e->begin, ", ", e->end, "] leave a gap of ", e->begin - expected, " bytes after ", after());
    expected = e->end;
    prev = e;
  }
  if (expected > data_size) {
    const auto* past = *std::find_if(by_offset.begin(), by_offset.end(),
                                     [&](const auto* e) { return e->end > data_size; });
    fail<IoError>(file, ": truncated: entry ", quote_name(past->name), " data_offsets [", past->begin,
                  ", ", past->end, "] run past the end of the data buffer (", data_size, " bytes)");
  }
  FEC_CHECK(expected == data_size, ParseError, file, ": entries cover ", expected,
            " bytes of data but the data buffer holds ", data_size,
            " (the last entry must end at the end of the file)");

  std::sort(h.entries.begin(), h.entries.end(),
            [](const auto& a, const auto& b) { return a.name < b.name; });
  return h;
}

}  // namespace detail

inline std::int64_t SafetensorsEntry::numel() const {
  return detail::file_numel<ValueError>(shape, detail::concat_message("SafetensorsEntry::numel(): entry ",
                                                                       detail::quote_name(name)));
}

/// A safetensors file, header parsed and validated; tensor bytes are read on request.
/// Reading from the same object is not thread-safe (a file-backed one shares one stream).
class SafetensorsFile {
 public:
  /// Opens `path` and validates its header. Throws IoError / ParseError (see file comment).
  static SafetensorsFile open(const std::filesystem::path& path) {
    SafetensorsFile f;
    f.label_ = path.string();
    const std::string where = detail::concat_message("SafetensorsFile::open(): ", detail::quote_name(f.label_));
    std::error_code ec;
    const bool regular = std::filesystem::is_regular_file(path, ec);
    FEC_CHECK(regular, IoError, where, ": ",
              ec ? ec.message() : std::string("not a regular file (missing, or a directory?)"));
    f.size_ = std::filesystem::file_size(path, ec);
    FEC_CHECK(!ec, IoError, where, ": cannot get the file size: ", ec.message());
    f.stream_ = std::make_unique<std::ifstream>(path, std::ios::binary);
    FEC_CHECK(f.stream_->is_open(), IoError, where, ": cannot open for reading");
    f.load_header(where);
    return f;
  }

  /// Parses a whole safetensors file held in memory (e.g. from a test or a network
  /// buffer); `label` names it in messages.
  static SafetensorsFile from_bytes(std::vector<std::byte> bytes, std::string label = "<memory>") {
    SafetensorsFile f;
    f.label_ = std::move(label);
    f.memory_ = std::move(bytes);
    f.size_ = f.memory_.size();
    f.load_header(detail::concat_message("SafetensorsFile::from_bytes(): ", detail::quote_name(f.label_)));
    return f;
  }

  /// The path (or label) used in messages.
  const std::string& label() const { return label_; }
  /// Every tensor, sorted by name.
  const std::vector<SafetensorsEntry>& entries() const { return entries_; }
  /// Tensor names, sorted.
  std::vector<std::string> names() const {
    std::vector<std::string> out;
    for (const auto& e : entries_) out.push_back(e.name);
    return out;
  }
  std::size_t size() const { return entries_.size(); }
  bool contains(std::string_view name) const { return find(name) != nullptr; }
  /// The entry called `name`; ValueError if there is none.
  const SafetensorsEntry& entry(std::string_view name) const {
    const SafetensorsEntry* e = find(name);
    FEC_CHECK(e != nullptr, ValueError, "SafetensorsFile::entry(): ", detail::quote_name(label_),
              " has no tensor ", detail::quote_name(name));
    return *e;
  }
  /// The "__metadata__" map (empty when the file has none).
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  /// File offset of the data buffer (8 + header length).
  std::uint64_t data_offset() const { return data_start_; }
  /// Total file size in bytes.
  std::uint64_t file_size() const { return size_; }

  /// Copies the stored bytes of `name` into `out`, whose size must be the entry's byte
  /// size (ShapeError otherwise).
  void read_raw_into(std::string_view name, std::span<std::byte> out) const {
    const SafetensorsEntry& e = entry(name);
    FEC_CHECK(out.size() == e.byte_size(), ShapeError, "SafetensorsFile::read_raw_into(): ",
              context(e), ": needs a buffer of ", e.byte_size(), " bytes, got ", out.size());
    read_at(data_start_ + e.begin, out.data(), out.size(), e);
    if (e.dtype == Dtype::boolean) detail::check_bool_bytes(out.data(), out.size(), context(e));
  }
  /// The stored bytes of `name`.
  std::vector<std::byte> read_raw(std::string_view name) const {
    std::vector<std::byte> out(entry(name).byte_size());
    read_raw_into(name, out);
    return out;
  }

  /// Fills `out` (size = the entry's element count, else ShapeError) with the tensor
  /// converted to T (see dtype.hpp for the rule; same dtype = one plain read). On any
  /// error `out` is left as it was.
  template <Element T>
  void read_into(std::string_view name, std::span<T> out) const {
    const SafetensorsEntry& e = entry(name);
    FEC_CHECK(out.size() == static_cast<std::uint64_t>(e.numel()), ShapeError,
              "SafetensorsFile::read_into(): ", context(e), ": needs ", e.numel(),
              " elements for shape ", detail::shape_text(e.shape), ", got ", out.size());
    constexpr Dtype to = dtype_of<T>;
    auto* dst = reinterpret_cast<std::byte*>(out.data());
    if (e.dtype == to && to != Dtype::boolean) {
      read_at(data_start_ + e.begin, dst, e.byte_size(), e);
      return;
    }
    std::vector<std::byte> raw(e.byte_size());
    read_raw_into(name, raw);
    const std::size_t n = out.size();
    // Into a floating type nothing can fail after read_raw_into validated BOOL bytes, so
    // convert in place; otherwise convert aside and copy only on success.
    if (is_floating(to) || e.dtype == to) {
      convert_elements(e.dtype, raw.data(), to, dst, n, context(e));
    } else {
      std::vector<std::byte> converted(n * sizeof(T));
      convert_elements(e.dtype, raw.data(), to, converted.data(), n, context(e));
      if (n != 0) std::memcpy(dst, converted.data(), converted.size());
    }
  }

  /// The tensor `name` converted to T, row-major (its shape is entry(name).shape).
  template <Element T>
  std::vector<T> read_as(std::string_view name) const {
    static_assert(!std::is_same_v<T, bool>,
                  "read_as<bool>: std::vector<bool> is bit-packed; use read_as<std::uint8_t>() "
                  "or read_into(name, std::span<bool>)");
    std::vector<T> out(static_cast<std::size_t>(entry(name).numel()));
    read_into(name, std::span<T>(out));
    return out;
  }

 private:
  SafetensorsFile() = default;

  std::string context(const SafetensorsEntry& e) const {
    return detail::concat_message(detail::quote_name(label_), " entry ", detail::quote_name(e.name));
  }

  const SafetensorsEntry* find(std::string_view name) const {
    auto it = std::lower_bound(entries_.begin(), entries_.end(), name,
                               [](const SafetensorsEntry& e, std::string_view n) { return e.name < n; });
    return it != entries_.end() && it->name == name ? &*it : nullptr;
  }

  // The only place bytes leave the source: bounds-checked against the size seen at open.
  void read_at(std::uint64_t offset, std::byte* dst, std::uint64_t n, std::string_view what) const {
    FEC_CHECK(offset <= size_ && n <= size_ - offset, IoError, detail::quote_name(label_), ": ", what,
              ": read of ", n, " bytes at offset ", offset, " past the end of the file (", size_,
              " bytes)");
    if (n == 0) return;
    if (!stream_) {
      std::memcpy(dst, memory_.data() + offset, n);
      return;
    }
    stream_->clear();
    stream_->seekg(static_cast<std::streamoff>(offset));
    stream_->read(reinterpret_cast<char*>(dst), static_cast<std::streamsize>(n));
    FEC_CHECK(stream_->good() && static_cast<std::uint64_t>(stream_->gcount()) == n, IoError,
              detail::quote_name(label_), ": ", what, ": short read (", stream_->gcount(), " of ", n,
              " bytes at offset ", offset, "); was the file changed after it was opened?");
  }
  void read_at(std::uint64_t offset, std::byte* dst, std::uint64_t n, const SafetensorsEntry& e) const {
    read_at(offset, dst, n, detail::concat_message("entry ", detail::quote_name(e.name)));
  }

  void load_header(const std::string& where) {
    FEC_CHECK(size_ >= 8, IoError, where, ": truncated: ", size_,
              " bytes, shorter than the 8-byte header length");
    std::byte len[8];
    read_at(0, len, 8, "header length");
    std::uint64_t n = 0;
    for (int i = 7; i >= 0; --i) n = (n << 8) | std::to_integer<std::uint64_t>(len[i]);
    FEC_CHECK(n <= safetensors_max_header_size, ParseError, where, ": header length ", n,
              " exceeds the limit of ", safetensors_max_header_size, " bytes");
    FEC_CHECK(n <= size_ - 8, IoError, where, ": truncated: header length ", n,
              " runs past the end of the file (", size_ - 8, " bytes after the length field)");
    std::string text(n, '\0');
    read_at(8, reinterpret_cast<std::byte*>(text.data()), n, "header");
    data_start_ = 8 + n;
    auto header = detail::parse_header(text, size_ - data_start_, where);
    entries_ = std::move(header.entries);
    metadata_ = std::move(header.metadata);
  }

  std::string label_;
  std::vector<std::byte> memory_;          // from_bytes: the whole file
  std::unique_ptr<std::ifstream> stream_;  // open: the file, read on demand
  std::uint64_t size_ = 0;
  std::uint64_t data_start_ = 0;
  std::vector<SafetensorsEntry> entries_;
  std::map<std::string, std::string> metadata_;
};

/// Collects tensors and metadata, then writes one safetensors file.
class SafetensorsWriter {
 public:
  /// Adds a tensor from its stored bytes (copied). ValueError for a reserved, duplicate
  /// or non-UTF-8 name or a negative size; ShapeError if the byte count does not match.
  void add(std::string name, Dtype dtype, Shape shape,
           std::span<const std::byte> bytes) {
    Pending& p = insert(std::move(name), dtype, shape, bytes.size(), "add");
    p.owned.assign(bytes.begin(), bytes.end());
  }
  /// Like add() but borrows `bytes`: they must stay alive and unchanged until the last
  /// write()/to_bytes() call. Nothing is copied until the file is written.
  void add_view(std::string name, Dtype dtype, Shape shape,
                std::span<const std::byte> bytes) {
    Pending& p = insert(std::move(name), dtype, shape, bytes.size(), "add_view");
    p.view = bytes;
    p.borrowed = true;
  }

  /// Adds typed values (values.size() must be the shape's element count), stored as
  /// `as` (default: T's own dtype, e.g. float -> F32). Converting to F16/BF16 rounds to
  /// nearest even; to an integer dtype values must be exact (ValueError otherwise).
  template <std::ranges::contiguous_range R>
    requires Element<std::ranges::range_value_t<R>>
  void add(std::string name, Shape shape, const R& values,
           std::optional<Dtype> as = std::nullopt) {
    using T = std::ranges::range_value_t<R>;
    const Dtype dtype = as.value_or(dtype_of<T>);
    const std::span<const T> v(std::ranges::data(values), std::ranges::size(values));
    check_count(name, shape, v.size(), "add");
    std::vector<std::byte> converted(v.size() * dtype_size(dtype));
    convert_elements(dtype_of<T>, reinterpret_cast<const std::byte*>(v.data()), dtype,
                     converted.data(), v.size(),
                     detail::concat_message("SafetensorsWriter::add(): ", detail::quote_name(name)));
    add(std::move(name), dtype, shape, converted);
  }
  /// Borrows typed values, stored as T's own dtype (see add_view for the lifetime rule).
  template <std::ranges::contiguous_range R>
    requires Element<std::ranges::range_value_t<R>>
  void add_view(std::string name, Shape shape, const R& values) {
    using T = std::ranges::range_value_t<R>;
    check_count(name, shape, std::ranges::size(values), "add_view");
    add_view(std::move(name), dtype_of<T>, shape,
             std::as_bytes(std::span<const T>(std::ranges::data(values), std::ranges::size(values))));
  }

  /// Sets one "__metadata__" string (replacing an earlier value for the key).
  void set_metadata(std::string key, std::string value) {
    check_utf8(key, "set_metadata");
    check_utf8(value, "set_metadata");
    metadata_[std::move(key)] = std::move(value);
  }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  std::size_t size() const { return pending_.size(); }
  bool contains(std::string_view name) const { return pending_.find(name) != pending_.end(); }

  /// The JSON header as written, space-padded to a multiple of 8 bytes.
  std::string header() const {
    std::string h = "{";
    bool first = true;
    if (!metadata_.empty()) {
      h += "\"__metadata__\":{";
      for (auto it = metadata_.begin(); it != metadata_.end(); ++it) {
        if (it != metadata_.begin()) h += ',';
        h += json_string(it->first);
        h += ':';
        h += json_string(it->second);
      }
      h += "}";
      first = false;
    }
    std::uint64_t offset = 0;
    for (const Pending* p : layout()) {
      const std::uint64_t n = p->bytes().size();
      if (!first) h += ',';
      h += json_string(p->name);
      h += detail::concat_message(":{\"dtype\":\"", dtype_name(p->dtype), "\",\"shape\":[");
      for (std::size_t i = 0; i < p->shape.size(); ++i) h += detail::concat_message(i ? "," : "", p->shape[i]);
      h += detail::concat_message("],\"data_offsets\":[", offset, ",", offset + n, "]}");
      offset += n;
      first = false;
    }
    h += "}";
    h.append((8 - h.size() % 8) % 8, ' ');
    FEC_CHECK(h.size() <= safetensors_max_header_size, ValueError, "SafetensorsWriter: header of ",
              h.size(), " bytes exceeds the safetensors limit of ", safetensors_max_header_size);
    return h;
  }

  /// Streams the file into `sink` (anything with write(std::span<const std::byte>)).
  template <class Sink>
  void write_to(Sink& sink) const {
    const std::string h = header();
    std::byte len[8];
    std::uint64_t n = h.size();
    for (auto& b : len) {
      b = static_cast<std::byte>(n & 0xffu);
      n >>= 8;
    }
    sink.write(std::span<const std::byte>(len, 8));
    sink.write(std::as_bytes(std::span<const char>(h.data(), h.size())));
    for (const Pending* p : layout()) sink.write(p->bytes());
  }

  /// The whole file as bytes.
  std::vector<std::byte> to_bytes() const {
    struct VectorSink {
      std::vector<std::byte>& out;
      void write(std::span<const std::byte> b) { out.insert(out.end(), b.begin(), b.end()); }
    };
    std::vector<std::byte> out;
    VectorSink sink{out};
    write_to(sink);
    return out;
  }

  /// Writes the file atomically (temporary + fsync + rename): on failure the previous
  /// file at `path` is intact. Throws IoError if it cannot be written.
  void write(const std::filesystem::path& path) const {
    atomic_write(path, [&](AtomicFile& f) { write_to(f); });
  }

 private:
  struct Pending {
    std::string name;
    Dtype dtype = Dtype::f32;
    Shape shape;
    std::vector<std::byte> owned;
    std::span<const std::byte> view;
    bool borrowed = false;
    std::span<const std::byte> bytes() const { return borrowed ? view : std::span<const std::byte>(owned); }
  };

  static std::string json_string(const std::string& s) {
    return nlohmann::json(s).dump(-1, ' ', false, nlohmann::json::error_handler_t::strict);
  }
  static void check_utf8(const std::string& s, const char* call) {
    try {
      (void)json_string(s);
    } catch (const nlohmann::json::exception&) {
      fail<ValueError>("SafetensorsWriter::", call, "(): ", detail::quote_name(s), " is not valid UTF-8");
    }
  }

  // Negative sizes are a ValueError; a shape that overflows the element count is a
  // ShapeError (it cannot match any byte count).
  static std::int64_t checked_numel_of(const Shape& shape, const std::string& where) {
    for (index_t s : shape)
      FEC_CHECK(s >= 0, ValueError, where, ": negative size in shape ", detail::shape_text(shape));
    return detail::file_numel<ShapeError>(shape, where);
  }

  static void check_count(const std::string& name, const Shape& shape, std::size_t count, const char* call) {
    const std::int64_t n = checked_numel_of(
        shape, detail::concat_message("SafetensorsWriter::", call, "(): ", detail::quote_name(name)));
    FEC_CHECK(static_cast<std::uint64_t>(n) == count, ShapeError, "SafetensorsWriter::", call, "(): ",
              detail::quote_name(name), ": shape ", detail::shape_text(shape), " has ", n, " elements, got ",
              count, " values");
  }

  Pending& insert(std::string name, Dtype dtype, Shape shape, std::size_t nbytes,
                  const char* call) {
    const std::string where = detail::concat_message("SafetensorsWriter::", call, "(): ", detail::quote_name(name));
    FEC_CHECK(name != "__metadata__", ValueError, where, ": the name is reserved for metadata");
    FEC_CHECK(!contains(name), ValueError, where, ": a tensor of this name was already added");
    FEC_CHECK(is_valid(dtype), ValueError, where, ": invalid dtype value ", static_cast<int>(dtype));
    check_utf8(name, call);
    const auto need = detail::byte_count(dtype, checked_numel_of(shape, where));
    FEC_CHECK(need.has_value() && *need == nbytes, ShapeError, where, ": shape ",
              detail::shape_text(shape), " of ", dtype_name(dtype), " needs ",
              need ? std::to_string(*need) : std::string("more than 2^64"), " bytes, got ", nbytes);
    Pending p;
    p.name = name;
    p.dtype = dtype;
    p.shape = shape;
    return pending_.emplace(std::move(name), std::move(p)).first->second;
  }

  // Reference writer order: larger-alignment dtypes first, then by name.
  std::vector<const Pending*> layout() const {
    std::vector<const Pending*> out;
    for (const auto& [name, p] : pending_) out.push_back(&p);
    std::stable_sort(out.begin(), out.end(), [](const Pending* a, const Pending* b) {
      return static_cast<int>(a->dtype) > static_cast<int>(b->dtype);
    });  // stable: names stay sorted within a dtype (the map iterates by name)
    return out;
  }

  std::map<std::string, Pending, std::less<>> pending_;
  std::map<std::string, std::string> metadata_;
};

}  // namespace fec::io
