// ProgressBar off a terminal (a log file): a line per log interval, then the finished line.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "fec/core/progress.hpp"

namespace {

std::string contents(std::FILE* f) {
  std::fflush(f);
  std::rewind(f);
  std::string s;
  for (int c; (c = std::fgetc(f)) != EOF;) s.push_back(static_cast<char>(c));
  return s;
}

int lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

TEST(ProgressBar, LogFileGetsOnlyTheFinishedLineWithinTheInterval) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    fec::ProgressBar bar("train", 10, f);  // 60 s interval: the updates below print nothing
    for (long i = 1; i <= 10; ++i) bar.update(i, "loss 1");
    bar.finish("loss 0.5");
    bar.finish("again");  // a second finish prints nothing
  }
  const std::string s = contents(f);
  std::fclose(f);
  EXPECT_EQ(lines(s), 1) << s;
  EXPECT_NE(s.find("train"), std::string::npos);
  EXPECT_NE(s.find("100%"), std::string::npos);
  EXPECT_NE(s.find("loss 0.5"), std::string::npos);
  EXPECT_EQ(s.find('\r'), std::string::npos);
}

TEST(ProgressBar, LogFileGetsALinePerIntervalWithoutEscapes) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    fec::ProgressBar bar("rollouts", 4, f, true, 0.0);  // interval 0: every unfinished update logs
    bar.update(1, "a");
    bar.update(2, "b");
    bar.update(4, "c");  // the total is finish()'s line
    bar.finish("done");
    bar.update(3, "late");  // after finish: nothing
  }
  const std::string s = contents(f);
  std::fclose(f);
  EXPECT_EQ(lines(s), 3) << s;
  EXPECT_NE(s.find(" 25%"), std::string::npos) << s;
  EXPECT_NE(s.find(" 50%"), std::string::npos) << s;
  EXPECT_EQ(s.find("late"), std::string::npos) << s;
  EXPECT_EQ(s.find('\033'), std::string::npos) << s;
}

TEST(ProgressBar, DisabledPrintsNothing) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    fec::ProgressBar bar("quiet", 2, f, false, 0.0);
    bar.update(1);
    bar.finish();
  }
  EXPECT_TRUE(contents(f).empty());
  std::fclose(f);
}

}  // namespace
