// Tests of fec/io/atomic_file.hpp: new and replaced files, a producer that throws mid-write,
// a process that dies mid-write (a real crash, in a forked child), and failures that must
// leave the old file and no temporary behind.
#include "fec/io/atomic_file.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>

#include "io_test_util.hpp"

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using test::read_file;
using test::TempDir;
using test::to_bytes;

TEST(AtomicWrite, CreatesNewFile) {
  TempDir dir;
  const auto path = dir / "new.bin";
  atomic_write(path, to_bytes("hello"));
  EXPECT_EQ(read_file(path), to_bytes("hello"));
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"new.bin"});
}

TEST(AtomicWrite, ReplacesExistingFileAndHandlesLargeWrites) {
  TempDir dir;
  const auto path = dir / "model.bin";
  atomic_write(path, to_bytes("old content"));
  // Mixed small and large appends, crossing the internal 64 KiB buffer.
  std::string big(300000, 'x');
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>('a' + i % 26);
  atomic_write(path, [&](AtomicFile& f) {
    f.write(std::string_view("head:"));
    f.write(std::string_view(big).substr(0, 70000));
    f.write(std::string_view(big).substr(70000, 10));
    f.write(std::string_view(big).substr(70010));
    EXPECT_EQ(f.bytes_written(), 5 + big.size());
  });
  EXPECT_EQ(read_file(path), to_bytes("head:" + big));
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"model.bin"});
}

TEST(AtomicWrite, ProducerThrowingMidWriteKeepsOldFile) {
  TempDir dir;
  const auto path = dir / "ckpt.bin";
  atomic_write(path, to_bytes("previous checkpoint"));
  std::filesystem::path temp;
  EXPECT_THROW(atomic_write(path,
                            [&](AtomicFile& f) {
                              f.write(std::string(200000, 'n'));  // some of it reaches the disk
                              temp = f.temp_path();
                              EXPECT_TRUE(std::filesystem::exists(temp));
                              throw std::runtime_error("simulated failure mid-write");
                            }),
               std::runtime_error);
  EXPECT_EQ(read_file(path), to_bytes("previous checkpoint"));
  EXPECT_FALSE(std::filesystem::exists(temp));
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"ckpt.bin"});
}

// A real crash: the child process dies (no unwinding, no destructors) half-way through the
// write. The old file must be intact; the stray temporary is the only trace.
TEST(AtomicWriteDeathTest, ProcessDyingMidWriteKeepsOldFile) {
  // "fast": the child is a plain fork that runs only the statement, in this directory (a
  // "threadsafe" child would re-run the whole test and make a directory of its own).
  GTEST_FLAG_SET(death_test_style, "fast");
  TempDir dir;
  const auto path = dir / "ckpt.bin";
  atomic_write(path, to_bytes("previous checkpoint"));
  EXPECT_EXIT(atomic_write(path,
                           [](AtomicFile& f) {
                             f.write(std::string(200000, 'n'));
                             std::_Exit(7);
                           }),
              ::testing::ExitedWithCode(7), "");
  EXPECT_EQ(read_file(path), to_bytes("previous checkpoint"));
  bool stray = false;
  for (const auto& name : dir.listing()) {
    if (name == "ckpt.bin") continue;
    EXPECT_EQ(name.rfind(".ckpt.bin.fec-tmp-", 0), 0u) << name;
    stray = true;
  }
  EXPECT_TRUE(stray);  // the child did get as far as creating and writing its temporary
  // The next successful write of the same file removes the dead writer's temporary.
  atomic_write(path, to_bytes("next checkpoint"));
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"ckpt.bin"});
  EXPECT_EQ(read_file(path), to_bytes("next checkpoint"));
}

/// The pid of a process that has exited (a forked child, reaped).
pid_t dead_pid() {
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  int status = 0;
  ::waitpid(child, &status, 0);
  return child;
}

std::vector<std::string> sorted(std::vector<std::string> v) {
  std::sort(v.begin(), v.end());
  return v;
}

TEST(AtomicWrite, NextSuccessfulWriteRemovesStaleTemporariesOfThatFileOnly) {
  TempDir dir;
  const auto path = dir / "ckpt.bin";
  const std::string dead = std::to_string(dead_pid());
  const std::string self = std::to_string(::getpid());
  const std::string alive = std::to_string(::getppid());  // a running process that is not this one
  const std::vector<std::string> stale = {
      ".ckpt.bin.fec-tmp-" + dead + "-0",
      ".ckpt.bin.fec-tmp-" + dead + "-17",
      ".ckpt.bin.fec-tmp-" + self + "-987654",  // this pid, but no temporary of this process
  };
  const std::vector<std::string> unrelated = {
      ".ckpt.bin.fec-tmp-" + alive + "-3",      // a writer that still runs
      ".other.bin.fec-tmp-" + dead + "-0",      // another file's temporary
      ".ckpt.bin2.fec-tmp-" + dead + "-0",
      "ckpt.bin.fec-tmp-" + dead + "-0",        // no leading dot
      ".ckpt.bin.fec-tmp-" + dead,              // no counter
      ".ckpt.bin.fec-tmp-" + dead + "-1x",
      ".ckpt.bin.fec-tmp-" + dead + "-1.bak",
      ".ckpt.bin.fec-tmp--5-1",
      ".ckpt.bin.fec-tmp-0-1",
      ".ckpt.bin.fec-tmp-" + dead + "-",
      ".ckpt.bin.fec-tmp-1234567890123456789012-1",
      ".ckpt.bin",
      "ckpt.bin.bak",
      "notes.txt",
  };
  for (const auto& name : stale) test::write_file(dir / name, to_bytes("partial"));
  for (const auto& name : unrelated) test::write_file(dir / name, to_bytes("keep me"));
  // Named like a stale temporary but not a regular file: left alone, and so is a link's target.
  const std::string dir_name = ".ckpt.bin.fec-tmp-" + dead + "-5";
  const std::string link_name = ".ckpt.bin.fec-tmp-" + dead + "-6";
  std::filesystem::create_directory(dir / dir_name);
  std::filesystem::create_symlink(dir / "notes.txt", dir / link_name);

  // A failed write removes nothing.
  EXPECT_THROW(atomic_write(path, [](AtomicFile&) { throw std::runtime_error("no"); }), std::runtime_error);
  for (const auto& name : stale) EXPECT_TRUE(std::filesystem::exists(dir / name)) << name;

  atomic_write(path, to_bytes("checkpoint"));
  std::vector<std::string> expect = unrelated;
  expect.insert(expect.end(), {"ckpt.bin", dir_name, link_name});
  EXPECT_EQ(sorted(dir.listing()), sorted(expect));
  for (const auto& name : unrelated) EXPECT_EQ(read_file(dir / name), to_bytes("keep me")) << name;
  EXPECT_EQ(read_file(path), to_bytes("checkpoint"));
  EXPECT_EQ(remove_stale_temporaries(path), 0u);  // nothing left to remove

  // Called directly it reports how many it removed.
  test::write_file(dir / stale[0], to_bytes("partial"));
  test::write_file(dir / stale[1], to_bytes("partial"));
  EXPECT_EQ(remove_stale_temporaries(path), 2u);
  EXPECT_EQ(sorted(dir.listing()), sorted(expect));
}

TEST(AtomicWrite, AnotherWriterStillWritingTheSameFileKeepsItsTemporary) {
  TempDir dir;
  const auto path = dir / "ckpt.bin";
  AtomicFile slow(path);  // this process, still writing
  slow.write(std::string_view("slow"));
  atomic_write(path, to_bytes("fast"));
  ASSERT_TRUE(std::filesystem::exists(slow.temp_path()));
  slow.commit();
  EXPECT_EQ(read_file(path), to_bytes("slow"));
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"ckpt.bin"});
}

TEST(AtomicWrite, MissingDirectoryIsIoError) {
  TempDir dir;
  try {
    atomic_write(dir / "no_such_dir" / "x.bin", to_bytes("data"));
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("x.bin"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(dir.listing().empty());
}

TEST(AtomicWrite, RenameOntoDirectoryFailsAndCleansUp) {
  TempDir dir;
  std::filesystem::create_directory(dir / "occupied");
  std::filesystem::create_directory(dir / "occupied" / "child");  // non-empty: rename must fail
  EXPECT_THROW(atomic_write(dir / "occupied", to_bytes("data")), IoError);
  EXPECT_TRUE(std::filesystem::is_directory(dir / "occupied" / "child"));
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"occupied"});
}

TEST(AtomicFile, UncommittedFileIsDiscarded) {
  TempDir dir;
  {
    AtomicFile f(dir / "a.bin");
    f.write(std::string_view("partial"));
    EXPECT_TRUE(std::filesystem::exists(f.temp_path()));
  }
  EXPECT_TRUE(dir.listing().empty());
}

TEST(AtomicFile, UseAfterCommitIsAnError) {
  TempDir dir;
  AtomicFile f(dir / "a.bin");
  f.write(std::string_view("x"));
  f.commit();
  EXPECT_THROW(f.write(std::string_view("y")), IoError);
  EXPECT_THROW(f.commit(), IoError);
  EXPECT_EQ(read_file(dir / "a.bin"), to_bytes("x"));
}

TEST(AtomicFile, PathWithoutFileNameIsRejected) {
  EXPECT_THROW(AtomicFile(std::filesystem::path("")), IoError);
  EXPECT_THROW(AtomicFile(std::filesystem::path("some/dir/")), IoError);
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io
