// tests/experiment/report_test.cpp: the results page is self-contained (nothing fetched), shows
// the tables, the curves and the strips, and escapes what it prints.
#include <gtest/gtest.h>

#include <regex>

#include "experiment/report.hpp"

namespace FEC_TEST_UNIT {

namespace ex = fec::experiment;

TEST(ExperimentReport, Base64MatchesRfc4648Vectors) {
  // RFC 4648 section 10.
  EXPECT_EQ(ex::base64(""), "");
  EXPECT_EQ(ex::base64("f"), "Zg==");
  EXPECT_EQ(ex::base64("fo"), "Zm8=");
  EXPECT_EQ(ex::base64("foo"), "Zm9v");
  EXPECT_EQ(ex::base64("foob"), "Zm9vYg==");
  EXPECT_EQ(ex::base64("fooba"), "Zm9vYmE=");
  EXPECT_EQ(ex::base64("foobar"), "Zm9vYmFy");
  EXPECT_EQ(ex::base64(std::string("\xff\x00\x80", 3)), "/wCA");
}

TEST(ExperimentReport, CurvesSvgDrawsOneLinePerConditionWithItsBand) {
  ex::Curves c;
  for (const char* cond : {"GTFuture", "WrongFuture"})
    for (std::int64_t step : {0, 50, 100}) {
      ex::Cell cell;
      cell.stat = {step * 0.5, 5.0, 3};
      c.by_condition[cond][step] = cell;
    }
  const std::string svg = ex::curves_svg(c, "curves <&>");
  EXPECT_EQ(svg.rfind("<svg xmlns=\"http://www.w3.org/2000/svg\"", 0), 0u);
  EXPECT_NE(svg.find("data-condition=\"GTFuture\""), std::string::npos);
  EXPECT_NE(svg.find("data-condition=\"WrongFuture\""), std::string::npos);
  EXPECT_EQ(svg.find("data-condition=\"NoFuture\""), std::string::npos);
  const std::regex polygon("<polygon class=\"band\"");
  EXPECT_EQ(std::distance(std::sregex_iterator(svg.begin(), svg.end(), polygon), std::sregex_iterator()), 2);
  EXPECT_NE(svg.find("curves &lt;&amp;&gt;"), std::string::npos);
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
}

TEST(ExperimentReport, PageIsSelfContainedWithTablesCurvesStripsAndFingerprint) {
  std::vector<ex::EpisodeRecord> r;
  for (int e = 0; e < 4; ++e) {
    ex::EpisodeRecord x;
    x.controller = "BC", x.benchmark = "CALVIN", x.task = "open_drawer", x.condition = "GTFuture", x.seed = 42;
    x.episode = e, x.success = e % 2 == 0;
    r.push_back(x);
  }
  ex::ReportInputs in;
  in.success = ex::success_table(r, {"open_drawer"});
  in.curves_svg = "<svg xmlns=\"http://www.w3.org/2000/svg\"><polyline class=\"curve\"/></svg>";
  in.strips = {{"open_drawer", std::string("\x89PNG\r\n\x1a\n", 8)}};
  in.fingerprint = {{"preset", "smoke"}, {"note", "<script>"}};
  in.phases = {{"evaluation", 1.5}};
  const std::string html = ex::results_html(in);
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(html.find("<table class=\"success\" data-controller=\"BC\" data-benchmark=\"CALVIN\">"), std::string::npos);
  EXPECT_NE(html.find("<td>50.0</td>"), std::string::npos);
  EXPECT_NE(html.find("<polyline class=\"curve\"/>"), std::string::npos);
  EXPECT_NE(html.find("src=\"data:image/png;base64,iVBORw0KGgo=\""), std::string::npos);
  EXPECT_NE(html.find("&lt;script&gt;"), std::string::npos);  // the fingerprint is escaped
  EXPECT_EQ(html.find("<script"), std::string::npos);
  // Nothing is loaded from anywhere: no src/href but data: URIs, no link or import.
  const std::regex external("(src|href)=\"(?!data:)");
  EXPECT_FALSE(std::regex_search(html, external));
  EXPECT_EQ(html.find("<link"), std::string::npos);
  EXPECT_EQ(html.find("@import"), std::string::npos);
  EXPECT_NE(html.find("No robustness episodes recorded."), std::string::npos);
}

}  // namespace FEC_TEST_UNIT
