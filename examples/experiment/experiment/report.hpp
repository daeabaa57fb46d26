// experiment/report.hpp: the pictures and the results page of fec-experiment.
//
// curves_svg() draws the BC+RL learning curves (mean over seeds, a band of one sample std);
// results_html() writes one self-contained page: the tables as HTML, the curves as inline
// SVG, the strips as PNG data URIs, the protocol fingerprint and the phase times. It loads
// nothing from anywhere, so it works opened from disk with no server.
#pragma once

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "experiment/records.hpp"

namespace fec::experiment {

inline std::string html_escape(std::string_view s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

inline std::string base64(std::string_view bytes) {
  static constexpr char table[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const unsigned v = (unsigned(static_cast<unsigned char>(bytes[i])) << 16) |
                       (unsigned(static_cast<unsigned char>(bytes[i + 1])) << 8) | static_cast<unsigned char>(bytes[i + 2]);
    out += table[(v >> 18) & 63], out += table[(v >> 12) & 63], out += table[(v >> 6) & 63], out += table[v & 63];
  }
  if (const std::size_t rest = bytes.size() - i; rest > 0) {
    unsigned v = unsigned(static_cast<unsigned char>(bytes[i])) << 16;
    if (rest == 2) v |= unsigned(static_cast<unsigned char>(bytes[i + 1])) << 8;
    out += table[(v >> 18) & 63], out += table[(v >> 12) & 63];
    out += rest == 2 ? table[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

inline const char* condition_colour(const std::string& c) {
  if (c == "GTFuture") return "#1b7837";
  if (c == "GenFuture") return "#2166ac";
  if (c == "NoFuture") return "#7f7f7f";
  return "#b2182b";  // WrongFuture
}

/// The learning curves as an SVG document: x = environment steps, y = success (%).
inline std::string curves_svg(const Curves& c, const std::string& title) {
  const double w = 640, h = 360, left = 60, right = 150, top = 36, bottom = 48;
  const double pw = w - left - right, ph = h - top - bottom;
  std::int64_t max_step = 1;
  for (const auto& [cond, steps] : c.by_condition)
    for (const auto& [step, cell] : steps) max_step = std::max(max_step, step);
  auto x = [&](double step) { return left + pw * step / double(max_step); };
  auto y = [&](double pct) { return top + ph * (1.0 - std::clamp(pct, 0.0, 100.0) / 100.0); };
  char buf[256];
  std::string s;
  std::snprintf(buf, sizeof buf,
                "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" viewBox=\"0 0 %.0f %.0f\" "
                "font-family=\"sans-serif\" font-size=\"12\">\n",
                w, h, w, h);
  s += buf;
  s += "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  std::snprintf(buf, sizeof buf, "<text x=\"%.0f\" y=\"20\" font-size=\"14\">%s</text>\n", left,
                html_escape(title).c_str());
  s += buf;
  for (int p = 0; p <= 100; p += 25) {
    std::snprintf(buf, sizeof buf,
                  "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#ddd\"/><text x=\"%.1f\" y=\"%.1f\" "
                  "text-anchor=\"end\">%d</text>\n",
                  left, y(p), left + pw, y(p), left - 6, y(p) + 4, p);
    s += buf;
  }
  for (int k = 0; k <= 4; ++k) {
    const double step = double(max_step) * k / 4.0;
    std::snprintf(buf, sizeof buf, "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%.0f</text>\n", x(step),
                  top + ph + 16, step);
    s += buf;
  }
  std::snprintf(buf, sizeof buf,
                "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">RL environment steps</text>\n"
                "<text x=\"14\" y=\"%.1f\" transform=\"rotate(-90 14 %.1f)\" text-anchor=\"middle\">success (%%)</text>\n",
                left + pw / 2, h - 8, top + ph / 2, top + ph / 2);
  s += buf;
  std::snprintf(buf, sizeof buf, "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"none\" stroke=\"#333\"/>\n",
                left, top, pw, ph);
  s += buf;
  int legend = 0;
  for (const auto& cond : condition_order()) {
    const auto it = c.by_condition.find(cond);
    if (it == c.by_condition.end() || it->second.empty()) continue;
    const char* col = condition_colour(cond);
    std::string band_up, band_down, line;
    for (const auto& [step, cell] : it->second) {
      std::snprintf(buf, sizeof buf, "%.1f,%.1f ", x(double(step)), y(cell.stat.mean + cell.stat.std));
      band_up += buf;
      std::snprintf(buf, sizeof buf, "%.1f,%.1f ", x(double(step)), y(cell.stat.mean));
      line += buf;
    }
    for (auto r = it->second.rbegin(); r != it->second.rend(); ++r) {
      std::snprintf(buf, sizeof buf, "%.1f,%.1f ", x(double(r->first)), y(r->second.stat.mean - r->second.stat.std));
      band_down += buf;
    }
    s += "<polygon class=\"band\" points=\"" + band_up + band_down + "\" fill=\"" + col + "\" fill-opacity=\"0.15\" stroke=\"none\"/>\n";
    s += "<polyline class=\"curve\" data-condition=\"" + cond + "\" points=\"" + line + "\" fill=\"none\" stroke=\"" +
         col + "\" stroke-width=\"2\"/>\n";
    std::snprintf(buf, sizeof buf,
                  "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" stroke-width=\"3\"/><text "
                  "x=\"%.1f\" y=\"%.1f\">%s</text>\n",
                  left + pw + 12, top + 14 + 20.0 * legend, left + pw + 32, top + 14 + 20.0 * legend, col,
                  left + pw + 38, top + 18 + 20.0 * legend, cond.c_str());
    s += buf;
    ++legend;
  }
  s += "</svg>\n";
  return s;
}

inline std::string success_html(const SuccessTable& t) {
  std::string out;
  for (const auto& ctrl : t.controllers)
    for (const auto& bench : t.benchmarks) {
      const auto it = t.rows.find({ctrl, bench});
      if (it == t.rows.end()) continue;
      out += "<table class=\"success\" data-controller=\"" + html_escape(ctrl) + "\" data-benchmark=\"" + bench +
             "\">\n<caption>" + html_escape(ctrl) + " on " + bench + "</caption>\n<tr><th>task</th>";
      for (const auto& c : t.conditions) out += "<th>" + c + "</th>";
      out += "</tr>\n";
      std::vector<std::string> rows = it->second;
      rows.push_back("average");
      for (const auto& row : rows) {
        out += row == "average" ? "<tr class=\"average\">" : "<tr>";
        out += "<td>" + html_escape(row) + "</td>";
        for (const auto& c : t.conditions) out += "<td>" + html_escape(format_cell(t.cell(ctrl, bench, row, c))) + "</td>";
        out += "</tr>\n";
      }
      out += "</table>\n";
    }
  return out;
}

inline std::string robustness_html(const RobustnessTable& t) {
  std::string out = "<table class=\"robustness\">\n<tr><th>transform</th>";
  for (const auto& c : t.conditions) out += "<th>" + c + "</th>";
  out += "</tr>\n";
  for (const auto& tr : t.transforms) {
    out += "<tr><td>" + html_escape(tr) + "</td>";
    for (const auto& c : t.conditions) {
      const auto it = t.cells.find({tr, c});
      out += "<td>" + html_escape(format_cell(it == t.cells.end() ? nullptr : &it->second)) + "</td>";
    }
    out += "</tr>\n";
  }
  return out + "</table>\n";
}

/// What results_html() puts on the page.
struct ReportInputs {
  SuccessTable success;
  RobustnessTable robustness;
  std::string curves_svg;                                  ///< empty: no curves yet
  std::vector<std::pair<std::string, std::string>> strips;  ///< (task, PNG bytes)
  nlohmann::json fingerprint, phases;
  std::string title = "fec-experiment";
  std::string notes;                                       ///< a paragraph under the title (plain text)
};

inline std::string results_html(const ReportInputs& in) {
  std::string h = "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" +
                  html_escape(in.title) + "</title>\n<style>\n"
                  "body{font-family:sans-serif;margin:2em;max-width:1100px;color:#222}\n"
                  "table{border-collapse:collapse;margin:0 1.5em 1.5em 0;display:inline-table;vertical-align:top}\n"
                  "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}\n"
                  "td:first-child,th:first-child{text-align:left}\ncaption{font-weight:bold;text-align:left}\n"
                  "tr.average{font-weight:bold}\nimg{image-rendering:pixelated;max-width:100%}\n"
                  "pre{background:#f4f4f4;padding:1em;overflow:auto;font-size:12px}\n"
                  "</style>\n</head>\n<body>\n";
  h += "<h1>" + html_escape(in.title) + "</h1>\n";
  if (!in.notes.empty()) h += "<p>" + html_escape(in.notes) + "</p>\n";
  h += "<h2 id=\"success\">Success rate (%), mean ± sample std over seeds</h2>\n" + success_html(in.success);
  h += "<h2 id=\"curves\">BC+RL learning curves</h2>\n";
  h += in.curves_svg.empty() ? std::string("<p>No BC+RL evaluations recorded.</p>\n") : in.curves_svg;
  h += "<h2 id=\"robustness\">Temporal robustness (BC, success %)</h2>\n";
  h += in.robustness.transforms.empty() ? std::string("<p>No robustness episodes recorded.</p>\n")
                                        : robustness_html(in.robustness);
  h += "<h2 id=\"strips\">Generated future (top) and the policy's rollout (bottom)</h2>\n";
  for (const auto& [task, png] : in.strips)
    h += "<figure class=\"strip\"><figcaption>" + html_escape(task) + "</figcaption><img alt=\"" + html_escape(task) +
         "\" src=\"data:image/png;base64," + base64(png) + "\"></figure>\n";
  h += "<h2 id=\"phases\">Phase wall times (s)</h2>\n<pre>" + html_escape(in.phases.dump(2)) + "</pre>\n";
  h += "<h2 id=\"fingerprint\">Protocol fingerprint</h2>\n<pre>" + html_escape(in.fingerprint.dump(2)) + "</pre>\n";
  h += "</body>\n</html>\n";
  return h;
}

}  // namespace fec::experiment
