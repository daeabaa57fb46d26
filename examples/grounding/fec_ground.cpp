// fec-ground: task grounding on the command line (paper Sec. III-C).
//
// Reads commands from standard input, one per line, grounds each in the kitchen ontology
// initialised from a scene state, and prints one JSON TaskSpec per line on standard output.
// A command that cannot be grounded prints one JSON object on standard error (or, with
// --errors-to-stdout, on standard output in input order):
//   {"line": 3, "command": "...", "command_bytes": 17, "error": "ambiguous", "message": "...", "candidates": [...]}
// The echoed command is cut to --max-echo bytes, so a 1 MB line gives a short error line.
// --grounding prints {"line", "command", "spec", "source", ...} per success; --explain adds
// the rule reasoner's reading (matched words, direction, conditions checked).
// Exit status: 0 when every command was grounded, 1 when some were not, 2 on a setup or
// usage error (an unknown flag included), with a JSON object on standard error.
//
//   echo "open the drawer" | fec-ground --seed open_drawer:3
//   fec-ground --state scene.json --reasoner http --endpoint http://127.0.0.1:8080/v1/chat/completions < cmds.txt
#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include <CLI/CLI.hpp>

#include <fec/grounding.hpp>

#include "kitchen_seed.hpp"

namespace {

using namespace fec::grounding;
using nlohmann::json;

void print_error(const json& j) {
  std::cerr << detail::safe_dump(j) << '\n';
  std::cerr.flush();
}

void print_line(std::ostream& out, const json& j) {
  out << detail::safe_dump(j) << '\n';
  out.flush();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fec-ground: commands on stdin -> one JSON task spec per line on stdout"};
  std::string ontology_path = FEC_KITCHEN_ONTOLOGY;
  std::string state_path, seed, reasoner_name = "rule", easing_name;
  std::optional<int> frames;
  bool print_grounding = false, errors_to_stdout = false, explain = false;
  std::size_t max_echo = 160;
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
  HttpReasonerOptions http;
#endif
  app.add_option("--ontology", ontology_path, "ontology JSON file")->capture_default_str();
  auto* state_opt = app.add_option("--state", state_path, "scene state JSON file (the kitchen's format)");
  auto* seed_opt = app.add_option("--seed", seed, "named kitchen seed: TASK:N (that task's initial state) or SCENE:N");
  state_opt->excludes(seed_opt);
  app.add_option("--reasoner", reasoner_name, "rule or http")->check(CLI::IsMember({"rule", "http"}))->capture_default_str();
  app.add_option("--frames", frames, "rollout frames T (default: the ontology's, 16)");
  app.add_option("--easing", easing_name, "linear, smoothstep, min_jerk or cosine (default: the ontology's)");
  app.add_flag("--grounding", print_grounding,
               "print {line, command, spec, source, ...} per line instead of the bare spec");
  app.add_flag("--errors-to-stdout", errors_to_stdout,
               "write failures to stdout too: one stream, in input order");
  app.add_flag("--explain", explain,
               "add \"explain\": why the task was chosen (matched words, direction, conditions checked)");
  app.add_option("--max-echo", max_echo, "bytes of the command echoed in output and errors")
      ->check(CLI::Range(std::size_t{16}, std::size_t{1} << 20))
      ->capture_default_str();
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
  app.add_option("--endpoint", http.endpoint, "chat-completions URL")->capture_default_str();
  app.add_option("--model", http.model, "model name")->capture_default_str();
  app.add_option("--api-key-env", http.api_key_env, "environment variable holding the API key")->capture_default_str();
  app.add_option("--timeout-ms", http.timeout_ms, "per-request timeout")->capture_default_str();
  app.add_option("--retries", http.max_retries, "retries after the first attempt")->capture_default_str();
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    print_error({{"error", "usage"}, {"message", std::string("fec-ground: ") + e.what() + "; see --help"}});
    return 2;
  }

  std::unique_ptr<Reasoner> reasoner;
  Ontology ontology;
  try {
    FEC_CHECK(!state_path.empty() || !seed.empty(), fec::ValueError, "fec-ground: give --state FILE or --seed NAME:N");
    const SceneState state = !state_path.empty() ? SceneState::from_json(read_json_file(state_path))
                                                 : fec::examples::kitchen_seed_state(seed);
    ontology = load_ontology(ontology_path, state.scene).initialise(state);
    SpecOptions spec;
    spec.frames = frames;
    if (!easing_name.empty())
      spec.easing = easing_from_name(easing_name);
    if (reasoner_name == "rule") {
      reasoner = std::make_unique<RuleReasoner>(RuleReasonerOptions{spec});
    } else {
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
      http.fallback.spec = spec;
      reasoner = std::make_unique<HttpReasoner>(http);
#else
      fec::fail<fec::ValueError>("fec-ground: built without libcurl; --reasoner http is not available");
#endif
    }
  } catch (const std::exception& e) {
    print_error({{"error", "setup"}, {"message", e.what()}});
    return 2;
  }

  const RuleReasoner explainer(RuleReasonerOptions{.spec = {frames, easing_name.empty() ? std::nullopt
                                                                    : std::optional(easing_from_name(easing_name))}});
  std::ostream& errors = errors_to_stdout ? std::cout : std::cerr;
  int failed = 0;
  long line_number = 0;
  std::string line;
  while (std::getline(std::cin, line)) {
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    const std::string echo = detail::bounded_text(line, max_echo);
    auto with_explain = [&](json j) {
      if (explain) j["explain"] = explainer.explain(line, ontology);
      return j;
    };
    try {
      const Grounding g = reasoner->ground(line, ontology);
      json out = g.spec.to_json();
      if (print_grounding || explain) {
        out = g.to_json();
        out["line"] = line_number;
        out["command"] = echo;
      }
      print_line(std::cout, with_explain(std::move(out)));
    } catch (const GroundingError& e) {
      ++failed;
      print_line(errors, with_explain({{"line", line_number}, {"command", echo}, {"command_bytes", line.size()},
                                       {"error", std::string(to_string(e.kind()))},
                                       {"message", detail::bounded_text(e.what(), 4 * max_echo + 512)},
                                       {"candidates", e.candidates()}}));
    } catch (const std::exception& e) {
      ++failed;
      print_line(errors, with_explain({{"line", line_number}, {"command", echo}, {"command_bytes", line.size()},
                                       {"error", "error"}, {"message", detail::bounded_text(e.what(), 4 * max_echo + 512)},
                                       {"candidates", json::array()}}));
    }
  }
  return failed == 0 ? 0 : 1;
}
