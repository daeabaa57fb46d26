// fec/io/atomic_file.hpp: write a file so that readers see either the old content or the
// complete new content, never a mix, whatever happens during the write.
//
// The classic POSIX recipe: write a temporary file in the target's own directory (so the
// rename stays on one filesystem), flush it, fsync it, rename() it over the target (atomic
// on POSIX), then fsync the directory so the rename itself is durable. If anything fails
// before the rename, or the producer throws, the temporary is removed and the target is
// untouched. A process killed mid-write leaves the target intact and at most one stray
// temporary named ".<target name>.fec-tmp-<pid>-<n>" next to it.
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
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "fec/core/error.hpp"

namespace fec::io {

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
    for (int attempt = 0; attempt < 100; ++attempt) {
      temp_ = dir / fec::detail::concat_message('.', target_.filename().string(), ".fec-tmp-", ::getpid(),
                                                 '-', counter.fetch_add(1));
      fd_ = ::open(temp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
      if (fd_ >= 0) break;
      if (errno != EEXIST) break;
    }
    if (fd_ < 0) {
      const int err = errno;
      fail<IoError>("AtomicFile(): cannot create temporary file '", temp_.string(), "' for '",
                    target_.string(), "': ", std::strerror(err));
    }
    buffer_.reserve(kBufferSize);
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
    sync_directory();
  }

  /// Drops the temporary; the target is untouched. Safe to call more than once.
  void discard() noexcept {
    if (fd_ >= 0) {
      ::close(fd_);
      fd_ = -1;
    }
    if (!committed_ && !temp_.empty()) {
      ::unlink(temp_.c_str());
      temp_.clear();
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
