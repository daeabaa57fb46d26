// fec/io/atomic_file.hpp: write a file so that readers see either the old content or the
// complete new content, never a mix, whatever happens during the write.
//
// The classic POSIX recipe: write a temporary file in the target's own directory (so the
// rename stays on one filesystem), flush it, fsync it, rename() it over the target (atomic
// on POSIX), then fsync the directory so the rename itself is durable. If anything fails
// before the rename, or the producer throws, the temporary is removed and the target is
// untouched. A process killed mid-write leaves the target intact and one stray temporary
// named ".<target name>.fec-tmp-<pid>-<n>" next to it; the next successful write of the
// same target removes such strays (remove_stale_temporaries): exactly that name pattern,
// for that target only, regular files only, and only those whose writer is gone (its pid
// no longer runs, or it is this process's pid but not a temporary this process has open,
// i.e. left by an earlier process that had the same pid, as in a fresh container). Writers
// of the same target on other hosts sharing the directory are not told apart by pid.
//
// Notes: the new file gets mode 0666 & ~umask (the old file's mode is not copied); a
// symbolic link at the target path is replaced by the file, not followed. POSIX only.
#pragma once

#if !defined(__unix__) && !defined(__APPLE__)
#error "fec/io/atomic_file.hpp needs POSIX (open, fsync, rename)"
#endif

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <mutex>
#include <optional>
#include <set>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "fec/core/error.hpp"

namespace fec::io {

namespace detail {

inline constexpr std::string_view temporary_infix = ".fec-tmp-";

// Temporaries this process has open (full paths), so that a clean-up never removes one that
// is still being written by another thread.
inline std::mutex& open_temporaries_mutex() {
  static std::mutex m;
  return m;
}
inline std::set<std::string>& open_temporaries() {
  static std::set<std::string> s;
  return s;
}

// Parses a run of 1 to 18 decimal digits (no sign), else nullopt.
inline std::optional<long long> parse_digits(std::string_view s) {
  if (s.empty() || s.size() > 18) return std::nullopt;
  long long v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return std::nullopt;
    v = v * 10 + (c - '0');
  }
  return v;
}

// The writer's pid when `file` is named exactly ".<target_name>.fec-tmp-<pid>-<n>" (both
// decimal, pid > 0), else nullopt.
inline std::optional<long long> temporary_writer_pid(std::string_view file, std::string_view target_name) {
  if (file.size() < 1 + target_name.size() + temporary_infix.size() || file[0] != '.' ||
      file.substr(1, target_name.size()) != target_name ||
      file.substr(1 + target_name.size(), temporary_infix.size()) != temporary_infix)
    return std::nullopt;
  const std::string_view rest = file.substr(1 + target_name.size() + temporary_infix.size());
  const auto dash = rest.find('-');
  if (dash == std::string_view::npos) return std::nullopt;
  const auto pid = parse_digits(rest.substr(0, dash));
  if (!pid || *pid <= 0 || !parse_digits(rest.substr(dash + 1))) return std::nullopt;
  return pid;
}

// Whether a process with this pid exists (EPERM: it exists but belongs to someone else).
inline bool process_exists(long long pid) {
  if (pid <= 0 || pid > static_cast<long long>(std::numeric_limits<pid_t>::max())) return false;
  return ::kill(static_cast<pid_t>(pid), 0) == 0 || errno == EPERM;
}

}  // namespace detail

/// Removes the temporaries of `target` that writers killed mid-write left behind (see the
/// file comment for which count as stale) and returns how many it removed. Never throws: a
/// file it cannot inspect or remove stays. AtomicFile::commit() calls it.
inline std::size_t remove_stale_temporaries(const std::filesystem::path& target) noexcept {
  std::size_t removed = 0;
  try {
    if (target.empty() || !target.has_filename()) return 0;
    const std::string name = target.filename().string();
    const std::filesystem::path parent = target.parent_path();
    const std::filesystem::path dir = parent.empty() ? std::filesystem::path(".") : parent;
    const long long self = ::getpid();
    std::error_code ec;
    std::vector<std::filesystem::path> stale;
    for (std::filesystem::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
      const std::string file = it->path().filename().string();
      const auto pid = detail::temporary_writer_pid(file, name);
      if (!pid) continue;
      std::error_code sec;
      if (!std::filesystem::is_regular_file(it->symlink_status(sec)) || sec) continue;
      const std::filesystem::path path = dir / file;
      if (*pid == self) {
        const std::lock_guard<std::mutex> lock(detail::open_temporaries_mutex());
        if (detail::open_temporaries().contains(path.string())) continue;
      } else if (detail::process_exists(*pid)) {
        continue;
      }
      stale.push_back(path);
    }
    for (const auto& p : stale)
      if (::unlink(p.c_str()) == 0) ++removed;
  } catch (...) {  // allocation failure: leave the rest for the next write
  }
  return removed;
}

/// A file being written in place of `target`; nothing is visible at `target` until
/// commit(). Destroying it uncommitted (e.g. during stack unwinding) removes the temporary.
class AtomicFile {
 public:
  /// Creates the temporary next to `target`. Throws IoError if it cannot be created
  /// (missing directory, no permission).
  explicit AtomicFile(std::filesystem::path target) : target_(std::move(target)) {
    FEC_CHECK(!target_.empty() && target_.has_filename(), IoError,
              "AtomicFile(): target path '", target_.string(), "' names no file");
    const std::filesystem::path dir = directory();
    static std::atomic<std::uint64_t> counter{0};
    int err = 0;
    for (int attempt = 0; attempt < 100; ++attempt) {
      temp_ = dir / fec::detail::concat_message('.', target_.filename().string(), detail::temporary_infix,
                                                 ::getpid(), '-', counter.fetch_add(1));
      // Registered before the file exists, so a clean-up in another thread never sees it
      // unregistered (and takes it for a stray).
      {
        const std::lock_guard<std::mutex> lock(detail::open_temporaries_mutex());
        detail::open_temporaries().insert(temp_.string());
      }
      fd_ = ::open(temp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
      if (fd_ >= 0) break;
      err = errno;
      forget_temporary();
      if (err != EEXIST) break;
    }
    if (fd_ < 0)
      fail<IoError>("AtomicFile(): cannot create a temporary file in '", dir.string(), "' for '",
                    target_.string(), "': ", std::strerror(err));
    try {
      buffer_.reserve(kBufferSize);
    } catch (...) {
      discard();
      throw;
    }
  }

  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  ~AtomicFile() { discard(); }

  /// Appends bytes. Throws IoError on a write failure (disk full, ...); after a throw the
  /// file can only be discarded.
  void write(std::span<const std::byte> bytes) {
    FEC_CHECK(fd_ >= 0, IoError, "AtomicFile::write(): '", target_.string(),
              "' is already committed or discarded");
    if (buffer_.size() + bytes.size() > kBufferSize) flush_buffer();
    if (bytes.size() >= kBufferSize) {
      write_all(bytes.data(), bytes.size());
    } else {
      buffer_.insert(buffer_.end(), bytes.begin(), bytes.end());
    }
    written_ += bytes.size();
  }
  void write(const void* data, std::size_t size) {
    write(std::span<const std::byte>(static_cast<const std::byte*>(data), size));
  }
  void write(std::string_view text) { write(text.data(), text.size()); }

  /// Bytes appended so far.
  std::uint64_t bytes_written() const { return written_; }

  /// Flushes, fsyncs and renames the temporary over the target. Throws IoError (and
  /// removes the temporary, leaving the target as it was) if any step before the rename
  /// fails.
  void commit() {
    FEC_CHECK(fd_ >= 0, IoError, "AtomicFile::commit(): '", target_.string(),
              "' is already committed or discarded");
    try {
      flush_buffer();
      check_errno(::fsync(fd_) == 0, "fsync");
      const int fd = std::exchange(fd_, -1);
      check_errno(::close(fd) == 0, "close");
      check_errno(::rename(temp_.c_str(), target_.c_str()) == 0, "rename");
    } catch (...) {
      discard();
      throw;
    }
    committed_ = true;
    forget_temporary();
    sync_directory();
    remove_stale_temporaries(target_);
  }

  /// Drops the temporary; the target is untouched. Safe to call more than once.
  void discard() noexcept {
    if (fd_ >= 0) {
      ::close(fd_);
      fd_ = -1;
    }
    if (!committed_ && !temp_.empty()) {
      ::unlink(temp_.c_str());
      forget_temporary();
    }
  }

  const std::filesystem::path& target() const { return target_; }
  /// Where the bytes go until commit() (empty once committed or discarded).
  const std::filesystem::path& temp_path() const { return temp_; }

 private:
  static constexpr std::size_t kBufferSize = std::size_t{1} << 16;

  std::filesystem::path directory() const {
    const std::filesystem::path parent = target_.parent_path();
    return parent.empty() ? std::filesystem::path(".") : parent;
  }

  // Drops temp_ from this process's open temporaries and clears it.
  void forget_temporary() noexcept {
    if (temp_.empty()) return;
    try {
      const std::lock_guard<std::mutex> lock(detail::open_temporaries_mutex());
      detail::open_temporaries().erase(temp_.string());
    } catch (...) {  // std::mutex::lock may throw in theory; the entry then stays (harmless)
    }
    temp_.clear();
  }

  void check_errno(bool ok, const char* step) const {
    if (ok) return;
    const int err = errno;
    fail<IoError>("AtomicFile::commit(): ", step, " failed for '", target_.string(), "': ",
                  std::strerror(err));
  }

  void write_all(const std::byte* data, std::size_t size) {
    while (size > 0) {
      const ::ssize_t n = ::write(fd_, data, size);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        const int err = n < 0 ? errno : EIO;
        fail<IoError>("AtomicFile::write(): writing '", temp_.string(), "' for '",
                      target_.string(), "' failed: ", std::strerror(err));
      }
      data += n;
      size -= static_cast<std::size_t>(n);
    }
  }

  void flush_buffer() {
    if (buffer_.empty()) return;
    write_all(buffer_.data(), buffer_.size());
    buffer_.clear();
  }

  // Makes the rename durable. The file is already in place, so a failure here is not
  // reported (some filesystems refuse fsync on directories).
  void sync_directory() const noexcept {
    const int dfd = ::open(directory().c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd < 0) return;
    ::fsync(dfd);
    ::close(dfd);
  }

  std::filesystem::path target_;
  std::filesystem::path temp_;
  int fd_ = -1;
  bool committed_ = false;
  std::uint64_t written_ = 0;
  std::vector<std::byte> buffer_;
};

/// Writes `path` atomically with whatever `produce` appends to the AtomicFile it is given.
/// If `produce` throws, the exception propagates, the temporary is removed and the
/// previous file at `path` (if any) is left exactly as it was.
inline void atomic_write(const std::filesystem::path& path,
                         const std::function<void(AtomicFile&)>& produce) {
  AtomicFile file(path);
  produce(file);
  file.commit();
}

/// Writes `path` atomically with `bytes`.
inline void atomic_write(const std::filesystem::path& path, std::span<const std::byte> bytes) {
  atomic_write(path, [&](AtomicFile& f) { f.write(bytes); });
}

}  // namespace fec::io
