// tests/grounding/loopback_server.hpp: a tiny HTTP/1.1 server on 127.0.0.1 for the HTTP
// reasoner tests. It listens on an ephemeral port in a thread, serves one request per
// connection ("Connection: close"), records every request and answers with whatever the
// test's handler returns: any status and body, a delay (slow server), or a Content-Length
// larger than the body followed by a close (truncated transfer).
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace fec::test {

struct HttpRequest {
  std::string method, path;
  std::map<std::string, std::string> headers;  // lower-case names
  std::string body;
};

struct HttpReply {
  HttpReply(int status_ = 200, std::string body_ = {}, int delay_ms_ = 0)
      : status(status_), body(std::move(body_)), delay_ms(delay_ms_) {}

  int status = 200;
  std::string body;
  int delay_ms = 0;                           // wait before answering
  std::optional<std::size_t> declared_length;  // Content-Length to announce (truncation when > body)
};

class LoopbackServer {
 public:
  using Handler = std::function<HttpReply(const HttpRequest&, int index)>;

  explicit LoopbackServer(Handler handler) : handler_(std::move(handler)) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    if (fd_ < 0) throw std::runtime_error("LoopbackServer: socket() failed");
    int one = 1;
    ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || ::listen(fd_, 16) != 0) {
      ::close(fd_);
      throw std::runtime_error("LoopbackServer: bind/listen failed");
    }
    socklen_t len = sizeof addr;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    thread_ = std::thread([this] { serve(); });
  }

  ~LoopbackServer() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    ::close(fd_);
  }

  LoopbackServer(const LoopbackServer&) = delete;
  LoopbackServer& operator=(const LoopbackServer&) = delete;

  int port() const { return port_; }
  std::string url(const std::string& path = "/v1/chat/completions") const {
    return "http://127.0.0.1:" + std::to_string(port_) + path;
  }
  std::vector<HttpRequest> requests() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return requests_;
  }
  std::size_t count() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return requests_.size();
  }

 private:
  void serve() {
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      const int c = ::accept(fd_, nullptr, nullptr);
      if (c < 0) continue;
      handle(c);
      ::close(c);
    }
  }

  // Reads up to `want` more bytes (or until the header end when want == 0) with a deadline.
  bool read_more(int c, std::string& buf) {
    pollfd p{c, POLLIN, 0};
    if (::poll(&p, 1, 2000) <= 0) return false;
    char tmp[16384];
    const auto n = ::recv(c, tmp, sizeof tmp, 0);
    if (n <= 0) return false;
    buf.append(tmp, static_cast<std::size_t>(n));
    return true;
  }

  void send_all(int c, const std::string& data) {
    std::size_t off = 0;
    while (off < data.size()) {
      const auto n = ::send(c, data.data() + off, data.size() - off, MSG_NOSIGNAL);
      if (n <= 0) return;
      off += static_cast<std::size_t>(n);
    }
  }

  void handle(int c) {
    std::string buf;
    std::size_t header_end;
    while ((header_end = buf.find("\r\n\r\n")) == std::string::npos)
      if (!read_more(c, buf) || buf.size() > (1u << 20)) return;
    HttpRequest req;
    const std::string head = buf.substr(0, header_end);
    std::size_t line_end = head.find("\r\n");
    const std::string first = head.substr(0, line_end);
    const auto sp1 = first.find(' '), sp2 = first.find(' ', sp1 + 1);
    req.method = first.substr(0, sp1);
    req.path = first.substr(sp1 + 1, sp2 - sp1 - 1);
    for (std::size_t pos = line_end + 2; line_end != std::string::npos && pos < head.size();) {
      line_end = head.find("\r\n", pos);
      const std::string line = head.substr(pos, line_end == std::string::npos ? std::string::npos : line_end - pos);
      const auto colon = line.find(':');
      if (colon != std::string::npos) {
        std::string name = line.substr(0, colon), value = line.substr(colon + 1);
        std::transform(name.begin(), name.end(), name.begin(), [](unsigned char ch) { return std::tolower(ch); });
        value.erase(0, value.find_first_not_of(' '));
        req.headers[name] = value;
      }
      if (line_end == std::string::npos) break;
      pos = line_end + 2;
    }
    std::size_t length = 0;
    if (auto it = req.headers.find("content-length"); it != req.headers.end()) length = std::stoul(it->second);
    if (auto it = req.headers.find("expect"); it != req.headers.end()) send_all(c, "HTTP/1.1 100 Continue\r\n\r\n");
    std::string body = buf.substr(header_end + 4);
    while (body.size() < length)
      if (!read_more(c, body)) return;
    req.body = body.substr(0, length);
    int index;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      index = static_cast<int>(requests_.size());
      requests_.push_back(req);
    }
    const HttpReply reply = handler_(req, index);
    for (int waited = 0; waited < reply.delay_ms && !stop_; waited += 10)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (stop_) return;
    const std::size_t declared = reply.declared_length.value_or(reply.body.size());
    send_all(c, "HTTP/1.1 " + std::to_string(reply.status) + " Status\r\nContent-Type: application/json\r\n" +
                    "Content-Length: " + std::to_string(declared) + "\r\nConnection: close\r\n\r\n" + reply.body);
  }

  Handler handler_;
  int fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  mutable std::mutex mutex_;
  std::vector<HttpRequest> requests_;
};

}  // namespace fec::test
