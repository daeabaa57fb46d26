// fec/grounding/detail/command.hpp: how the rule reasoner reads a command before scoring it
// (issue 13): embedded JSON / markup is dropped (it is text, never a steer), the command is
// split into clauses, clauses that describe the current state ("the drawer is open, ...") are
// kept apart from the goal, and single-edit typos ("drawr", "ligth") are corrected by
// optimal-string-alignment distance against the ontology's vocabulary.
#pragma once

#include <algorithm>
#include <cctype>
#include <cstddef>
#include <iterator>
#include <set>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "fec/grounding/detail/text.hpp"

namespace fec::grounding::detail {

/// The command with every balanced {...} / [...] span, every <tag> and every element
/// <name>...</name> replaced by a clause break: text shaped like JSON or markup is never read as words, so an embedded
/// {"task": "open_drawer"} cannot choose the task. An unbalanced bracket is kept as text.
inline std::string strip_embedded_data(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '{' || c == '[') {
      int depth = 0;
      std::size_t j = i;
      for (; j < text.size(); ++j) {
        if (text[j] == '{' || text[j] == '[') ++depth;
        if (text[j] == '}' || text[j] == ']') --depth;
        if (depth == 0) break;
      }
      if (j < text.size()) {
        out += " , ";
        i = j;
        continue;
      }
    }
    if (c == '<') {
      const auto close = text.find('>', i);
      // A tag: "<" then a letter, "/" or "!" up to the next ">" on the same line.
      if (close != std::string_view::npos && i + 1 < close &&
          (std::isalpha(static_cast<unsigned char>(text[i + 1])) || text[i + 1] == '/' || text[i + 1] == '!')) {
        // An element <name ...>...</name> goes whole: its content is markup, not words.
        std::size_t end = close;
        if (std::isalpha(static_cast<unsigned char>(text[i + 1]))) {
          std::size_t n = i + 1;
          while (n < close && (std::isalnum(static_cast<unsigned char>(text[n])) || text[n] == '_' || text[n] == '-')) ++n;
          const std::string closing = "</" + std::string(text.substr(i + 1, n - i - 1)) + ">";
          if (const auto c2 = text.find(closing, close); c2 != std::string_view::npos) end = c2 + closing.size() - 1;
        }
        out += " , ";
        i = end;
        continue;
      }
    }
    out += c;
  }
  return out;
}

/// One word of a command, lower-cased; `clause` counts clause breaks before it.
struct RawWord {
  std::string text;
  int clause = 0;
};

/// Words ("it's" -> "it", "is"; "isn't" -> "is", "not") and clause breaks (punctuation,
/// "but", "because", "since", "so", "if", "as", "when", "while", and "that" / "which" before a
/// copula, which opens a describing relative clause).
inline std::vector<RawWord> split_words(std::string_view text) {
  std::vector<RawWord> out;
  int clause = 0;
  std::string cur;
  auto push = [&](std::string w) {
    static constexpr std::string_view kBreakers[] = {"but", "because", "since", "so", "if", "as", "when", "while",
                                                      "although", "though", "cause", "cuz"};
    if (std::find(std::begin(kBreakers), std::end(kBreakers), w) != std::end(kBreakers)) {
      ++clause;
      return;
    }
    out.push_back({std::move(w), clause});
  };
  auto flush = [&] {
    if (cur.empty()) return;
    std::string w = std::move(cur);
    cur.clear();
    // Contractions: the tokenizer drops apostrophes, so "it's" arrives here as "its" only when
    // the apostrophe was skipped; the caller passes them through as "it's".
    const auto ap = w.find('\'');
    if (ap != std::string::npos) {
      const std::string head = w.substr(0, ap), tail = w.substr(ap + 1);
      if (tail == "s" && (head == "it" || head == "that" || head == "there" || head == "here" || head == "what" ||
                          head == "everything" || head == "something")) {
        push(head);
        push("is");
        return;
      }
      if (tail == "s") {  // "drawer's": possessive, or "is" before a state word (decided below)
        push(w);
        return;
      }
      if (tail == "re") {
        push(head);
        push("are");
        return;
      }
      if (tail == "t" && head.size() > 1 && head.back() == 'n') {
        const std::string base = head.substr(0, head.size() - 1);
        if (base == "is" || base == "are" || base == "was" || base == "were") {
          push(base);
          push("not");
          return;
        }
      }
      w.erase(std::remove(w.begin(), w.end(), '\''), w.end());
    }
    push(std::move(w));
  };
  for (std::size_t i = 0; i < text.size(); ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (std::isalnum(c)) {
      cur += static_cast<char>(std::tolower(c));
    } else if (c == '\'' && !cur.empty() && i + 1 < text.size() && std::isalpha(static_cast<unsigned char>(text[i + 1]))) {
      cur += '\'';
    } else {
      flush();
      if (c == ',' || c == ';' || c == '.' || c == '!' || c == '?' || c == ':' || c == '(' || c == ')' || c == '\n')
        ++clause;
    }
  }
  flush();
  // "the drawer's open" reads as "the drawer is open"; "the drawer's handle" as "drawers handle".
  static constexpr std::string_view kStateWords[] = {"open", "closed", "shut", "on", "off", "lit", "out", "in",
                                                     "already", "still", "not", "too", "dark", "bright", "stuck"};
  for (std::size_t i = 0; i < out.size(); ++i) {
    auto& w = out[i].text;
    if (w.size() < 3 || w.compare(w.size() - 2, 2, "'s") != 0) continue;
    const std::string head = w.substr(0, w.size() - 2);
    if (i + 1 < out.size() && out[i + 1].clause == out[i].clause &&
        std::find(std::begin(kStateWords), std::end(kStateWords), out[i + 1].text) != std::end(kStateWords)) {
      const int clause = out[i].clause;
      w = head;
      out.insert(out.begin() + static_cast<std::ptrdiff_t>(i + 1), RawWord{"is", clause});
    } else {
      w = head + "s";
    }
  }
  // "the bulb that is lit": the relative clause after "that" / "which" describes the state.
  for (std::size_t i = 0; i + 1 < out.size(); ++i)
    if ((out[i].text == "that" || out[i].text == "which") &&
        (out[i + 1].text == "is" || out[i + 1].text == "are" || out[i + 1].text == "was"))
      for (std::size_t k = i; k < out.size(); ++k) ++out[k].clause;
  return out;
}

inline bool is_copula(std::string_view w) {
  static constexpr std::string_view k[] = {"is", "are", "was", "were", "seems", "seem", "looks", "appears",
                                            "remains", "stays", "already", "currently", "still"};
  return std::find(std::begin(k), std::end(k), w) != std::end(k);
}

/// Words that make a clause a goal even when it has a copula ("make sure the drawer is
/// closed", "I want it to be open").
inline bool is_goal_marker(std::string_view w) {
  static constexpr std::string_view k[] = {"want", "need", "needs", "should", "must", "make", "ensure", "sure",
                                            "let", "get", "leave", "keep", "like", "wish", "until", "ought", "have",
                                            "has", "needed", "wanted", "prefer"};
  return std::find(std::begin(k), std::end(k), w) != std::end(k);
}

/// Optimal string alignment distance (Levenshtein plus adjacent transposition), stopping
/// early once it exceeds `limit`.
inline std::size_t edit_distance(std::string_view a, std::string_view b, std::size_t limit = 2) {
  const std::size_t n = a.size(), m = b.size();
  if ((n > m ? n - m : m - n) > limit) return limit + 1;
  std::vector<std::vector<std::size_t>> d(n + 1, std::vector<std::size_t>(m + 1));
  for (std::size_t i = 0; i <= n; ++i) d[i][0] = i;
  for (std::size_t j = 0; j <= m; ++j) d[0][j] = j;
  for (std::size_t i = 1; i <= n; ++i) {
    std::size_t row_min = limit + 1;
    for (std::size_t j = 1; j <= m; ++j) {
      const std::size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
      row_min = std::min(row_min, d[i][j]);
    }
    if (row_min > limit) return limit + 1;
  }
  return d[n][m];
}

/// Everyday words one edit away from kitchen vocabulary that are words in their own right and
/// must never be "corrected" (tests/grounding/typo_test.cpp lists the near-miss pairs).
inline bool is_guarded_word(std::string_view w) {
  static constexpr std::string_view k[] = {
      "lid",    "lift",  "left",   "bright", "fight", "night",  "tight",  "sight",  "might",  "poor",   "floor",
      "lock",   "clock", "flock",  "never",  "tower", "mower",  "lover",  "over",   "oven",   "shout",  "shot",
      "more",   "mode",  "love",   "plate",  "plane", "space",  "stove",  "stone",  "score",  "show",   "slow",
      "snow",   "onto",  "ball",   "call",   "wall",  "tall",   "fail",   "fill",   "full",   "bull",   "poll",
      "pill",   "bush",  "posh",   "candle", "twitch", "self",  "unable", "burn",   "torn",   "tune",   "sink",
      "link",   "pine",  "glue",   "clue",   "tube",  "cute",   "trick",  "crop",   "drip",   "damp",   "camp",
      "ramp",   "limp",  "odor",   "font",   "know",  "knot",   "trip",   "sleep",  "sweet",  "shore",  "plate",
      "mellow", "fellow", "greet", "wide",   "ride",  "site",   "tide",   "size",   "band",   "hard",   "here",
      "were",   "what",  "with",   "when",   "then",  "than",   "they",   "them",   "from",   "into",   "done",
      "dont",   "want",  "wait",   "went",   "dark",  "lamb",   "dear",   "deer",   "door",   "doors",  "gift",
      "life",   "loft",  "soft",   "lever",  "level", "lower",  "power",  "cover",  "shut",   "hut",    "show",
      "pulls",  "push",  "pull",   "side",   "slide", "slid",   "hand",   "handy",  "open",   "oven",   "opens",
      "lite",   "lights", "blocks", "rock",  "sock",   "deck",   "desk",   "disk",   "dish",
      "fish",   "wish",  "swish",  "twist",  "wrist", "witch",  "stitch", "pitch",  "ditch",  "hitch",  "itch",
      "shelf",  "shell", "smell",  "spell",  "swell", "well",   "tell",   "sell",   "bell",   "fell",   "yell"};
  return std::find(std::begin(k), std::end(k), w) != std::end(k);
}

/// A word's correction: the vocabulary word one edit away from it, when exactly one such word
/// exists (compared on stems, so "drawers" and "drawer" count once), the word is not itself in
/// the vocabulary, not guarded, at least 3 letters long and the target at least 4; otherwise
/// the word unchanged. `vocabulary` holds raw lower-case words, `stems` their stems.
inline std::string correct_word(const std::string& w, const std::set<std::string>& vocabulary,
                                const std::set<std::string>& stems) {
  if (w.size() < 3 || vocabulary.count(w) || is_guarded_word(w) || is_filler(w)) return w;
  if (std::any_of(w.begin(), w.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); })) return w;
  const std::string ws = stem(w);
  if (stems.count(ws)) return w;
  // Candidates by stem; a dropped letter is the commonest slip, so when several stems fit,
  // the one target longer than the word wins if it is the only one ("drawr": "drawer", not
  // "draw"); otherwise the word is left alone.
  std::vector<std::string> found, found_stems;
  for (const auto& v : vocabulary) {
    if (v.size() < 4) continue;
    const std::string vs = stem(v);
    if (std::find(found_stems.begin(), found_stems.end(), vs) != found_stems.end()) continue;
    if (edit_distance(w, v, 1) == 1 || edit_distance(ws, vs, 1) == 1) {
      found.push_back(v);
      found_stems.push_back(vs);
    }
  }
  if (found.size() == 1) return found.front();
  std::string longer;
  for (const auto& v : found)
    if (v.size() > w.size()) {
      if (!longer.empty()) return w;
      longer = v;
    }
  return longer.empty() ? w : longer;
}

}  // namespace fec::grounding::detail
