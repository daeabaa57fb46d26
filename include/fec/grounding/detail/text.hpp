// fec/grounding/detail/text.hpp: the one normaliser for commands, aliases and vocabulary.
//
// Lower-cases, splits on anything that is not a letter or digit, drops filler words and
// applies a light suffix stemmer ("opening", "opened", "opens" -> "open"; "closed",
// "close" -> "clos"), so the rule reasoner and the lint pass compare words the same way.
#pragma once

#include <algorithm>
#include <iterator>
#include <cctype>
#include <string>
#include <string_view>
#include <vector>

namespace fec::grounding::detail {

inline bool is_filler(std::string_view w) {
  // Politeness and determiners only; words that carry direction or place (on, off, up,
  // down, in, into, left, out) are kept.
  static constexpr std::string_view kFiller[] = {
      "a",     "an",   "the",   "please", "pls",  "kindly", "can",   "could", "would", "will",
      "you",   "your", "i",     "me",     "my",   "we",     "us",    "it",    "its",   "this",
      "that",  "now",  "then",  "just",   "go",   "ahead",  "robot", "hey",   "and",   "of",
      "there", "some", "ok"};
  return std::find(std::begin(kFiller), std::end(kFiller), w) != std::end(kFiller);
}

inline bool is_vowel(char c) { return c == 'a' || c == 'e' || c == 'i' || c == 'o' || c == 'u'; }

/// A small suffix stemmer: enough to fold English verb and plural forms, applied to both
/// sides of every comparison so it never needs to produce real words.
inline std::string stem(std::string w) {
  auto ends = [&](std::string_view s) {
    return w.size() >= s.size() && std::string_view(w).substr(w.size() - s.size()) == s;
  };
  bool stripped = false;
  if (w.size() > 5 && ends("ing")) {
    w.resize(w.size() - 3);
    stripped = true;
  } else if (w.size() > 4 && ends("ed")) {
    w.resize(w.size() - 2);
    stripped = true;
  } else if (w.size() > 4 && (ends("ches") || ends("shes") || ends("sses") || ends("xes"))) {
    w.resize(w.size() - 2);
  } else if (w.size() > 3 && ends("s") && !ends("ss") && !ends("us") && !ends("is")) {
    w.resize(w.size() - 1);
  }
  // "shutting" -> "shutt" -> "shut"; keep "ll", "ss" ("pulled" -> "pull").
  if (stripped && w.size() > 2 && w[w.size() - 1] == w[w.size() - 2] && !is_vowel(w.back()) &&
      w.back() != 'l' && w.back() != 's')
    w.pop_back();
  if (w.size() > 3 && w.back() == 'e') w.pop_back();
  return w;
}

/// Tokens of a text after lower-casing, splitting, filler removal and stemming.
inline std::vector<std::string> tokenize(std::string_view text) {
  std::vector<std::string> out;
  std::string cur;
  auto flush = [&] {
    if (!cur.empty() && !is_filler(cur)) out.push_back(stem(cur));
    cur.clear();
  };
  for (char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (std::isalnum(c)) cur += static_cast<char>(std::tolower(c));
    else if (c == '\'') continue;  // "don't" -> "dont", "drawer's" -> "drawers"
    else flush();
  }
  flush();
  return out;
}

/// The normalised form of a phrase: its tokens joined by single spaces.
inline std::string normalize_phrase(std::string_view text) {
  std::string out;
  for (const auto& t : tokenize(text)) {
    if (!out.empty()) out += ' ';
    out += t;
  }
  return out;
}

/// `snake_case_name` -> "snake case name", so ontology identifiers double as vocabulary.
inline std::string words_of_identifier(std::string_view id) {
  std::string s(id);
  std::replace(s.begin(), s.end(), '_', ' ');
  return s;
}

/// At most `max_bytes` of a text (cut on a UTF-8 character boundary), followed by
/// "... (N bytes)" when cut, so errors and echoes stay bounded (a 1 MB command gives a short
/// line).
inline std::string bounded_text(std::string_view text, std::size_t max_bytes = 160) {
  if (text.size() <= max_bytes) return std::string(text);
  std::size_t cut = max_bytes;
  while (cut > 0 && (static_cast<unsigned char>(text[cut]) & 0xC0) == 0x80) --cut;
  return std::string(text.substr(0, cut)) + "... (" + std::to_string(text.size()) + " bytes)";
}

}  // namespace fec::grounding::detail
