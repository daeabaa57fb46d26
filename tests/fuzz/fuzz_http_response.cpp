// fuzz_http_response: what the HTTP reasoner does with a server's response body (a
// chat-completion envelope whose message content is the TaskSpec JSON): HttpReasoner::answer_of
// with the TaskSpec schema, then TaskSpec::from_json. Bad responses may be refused with a
// fec::Error (the reasoner then falls back to the rule reasoner); nothing else may escape,
// crash or leak.
#include <cstddef>
#include <cstdint>
#include <string>

#include "fec/grounding/http_reasoner.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string body(reinterpret_cast<const char*>(data), size);
  try {
    const nlohmann::json answer = fec::grounding::HttpReasoner::answer_of(body, fec::grounding::TaskSpec::schema());
    (void)fec::grounding::TaskSpec::from_json(answer).to_json();
  } catch (const fec::Error&) {
  }
  return 0;
}
