// tests/bad_input/table_test.cpp: docs/bad_input.md stays true. Each row of its table names an
// entry point, a bad input, the error type, one string the message must contain, and the test
// that asserts it; this test reads the table and checks, for every row, that the named test
// exists in the named file and that its body holds an assertion (throws_with<E> or
// expect_error<E>, E the row's error type) with exactly that string as one of its parts.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace FEC_TEST_UNIT {

struct Row {
  int line = 0;
  std::vector<std::string> cells;
};

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::string trim(std::string s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '`')) s.erase(s.begin());
  while (!s.empty() && (s.back() == ' ' || s.back() == '`')) s.pop_back();
  return s;
}

// The table's body rows: lines that start with "| `" (the header and the rule do not).
std::vector<Row> table_rows(const std::string& text) {
  std::vector<Row> rows;
  std::istringstream in(text);
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.rfind("| `", 0) != 0) continue;
    Row r{.line = n, .cells = {}};
    std::string cell;
    for (std::size_t i = 1; i < line.size(); ++i) {
      if (line[i] == '|' && line[i - 1] != '\\') {
        r.cells.push_back(trim(cell));
        cell.clear();
      } else {
        cell += line[i];
      }
    }
    rows.push_back(r);
  }
  return rows;
}

// The body of TEST(suite, name) (or TEST_F / TEST_P): from its line to the next test or the end.
std::string test_body(const std::string& source, const std::string& suite, const std::string& name) {
  for (const char* macro : {"TEST(", "TEST_F(", "TEST_P("}) {
    const std::string head = std::string(macro) + suite + ", " + name + ")";
    const std::size_t at = source.find(head);
    if (at == std::string::npos) continue;
    std::size_t end = source.find("\nTEST", at + head.size());
    return source.substr(at, end == std::string::npos ? std::string::npos : end - at);
  }
  return {};
}

TEST(BadInputTable, EveryRowNamesATestThatAssertsItsErrorTypeAndMessage) {
  const std::string doc = std::string(FEC_SOURCE_DIR) + "/docs/bad_input.md";
  const std::vector<Row> rows = table_rows(read_text(doc));
  ASSERT_GE(rows.size(), 60u) << doc << " lost its table";
  std::set<std::string> seen;
  for (const Row& r : rows) {
    const std::string where = doc + ":" + std::to_string(r.line);
    ASSERT_EQ(r.cells.size(), 6u) << where << ": expected 6 columns (entry point, bad input, error, message names, "
                                     "test file, test)";
    const std::string &entry = r.cells[0], &error = r.cells[2], &needle = r.cells[3], &file = r.cells[4],
                      &test = r.cells[5];
    EXPECT_TRUE(seen.insert(entry + " / " + r.cells[1]).second) << where << ": a second row for " << entry;
    const std::size_t dot = test.find('.');
    ASSERT_NE(dot, std::string::npos) << where << ": the test '" << test << "' is not Suite.Name";
    const std::string source = read_text(std::string(FEC_SOURCE_DIR) + "/" + file);
    ASSERT_FALSE(source.empty()) << where << ": cannot read " << file;
    const std::string body = test_body(source, test.substr(0, dot), test.substr(dot + 1));
    ASSERT_FALSE(body.empty()) << where << ": " << file << " has no test " << test;
    // The assertion that expects the needle is the nearest throws_with / expect_error before it.
    const std::size_t at = body.find('"' + needle + '"');
    ASSERT_NE(at, std::string::npos) << where << ": " << test << " does not expect the message part \"" << needle
                                     << "\"";
    const std::size_t tw = body.rfind("throws_with<", at), ee = body.rfind("expect_error<", at);
    const std::size_t call = tw == std::string::npos ? ee : ee == std::string::npos ? tw : std::max(tw, ee);
    ASSERT_NE(call, std::string::npos) << where << ": \"" << needle << "\" in " << test
                                       << " is not in a throws_with or expect_error";
    std::string type = body.substr(body.find('<', call) + 1);
    type = type.substr(0, type.find('>'));
    if (type.rfind("fec::", 0) == 0) type = type.substr(5);
    EXPECT_EQ(type, error) << where << ": " << test << " expects \"" << needle << "\" from a " << type;
  }
}

}  // namespace FEC_TEST_UNIT
