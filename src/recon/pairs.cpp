#include "recon/pairs.hpp"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

#include "util/atomic_file.hpp"
#include "util/text_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps::recon {
namespace {

// A pair file lists each reference with its neighbours, a short line each: the
// caps hold far more views than a scene has, in bounded memory.
constexpr TextLimits kPairText{size_t{1} << 20, uint64_t{64} << 20};

// Tokens of a pair file with the line each came from, for messages.
class Tokens {
 public:
  Tokens(const std::string& path) : path_(path) {
    TextFile file(path, kPairText, "a pair file");
    std::string line;
    while (file.next(line)) {
      for (const std::string_view word : split_fields(line)) tokens_.push_back({std::string(word), file.line_number()});
    }
    last_line_ = file.line_number();
  }

  bool done() const { return next_ == tokens_.size(); }

  // At the next token (or the file's end): what is there is wrong or missing.
  [[noreturn]] void fail(const std::string& what) const {
    raise(next_ < tokens_.size() ? tokens_[next_].line : last_line_, what);
  }
  // At the token just read: it is well formed but contradicts the rest.
  [[noreturn]] void fail_last(const std::string& what) const { raise(tokens_[next_ - 1].line, what); }

  size_t integer(const std::string& what, size_t limit) {
    if (done()) fail("expected " + what + ", found the end of the file");
    const std::string& text = tokens_[next_].text;
    size_t value = 0;
    const auto [end, status] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (status != std::errc() || end != text.data() + text.size())
      fail("expected a non-negative integer for " + what + ", found '" + text.substr(0, 40) + "'");
    if (value >= limit)
      fail(what + " " + text + " is out of range (the scene has " + std::to_string(limit) + " views)");
    ++next_;
    return value;
  }

  double number(const std::string& what) {
    if (done()) fail("expected " + what + ", found the end of the file");
    const std::string& text = tokens_[next_].text;
    double value = 0;
    const auto [end, status] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (status != std::errc() || end != text.data() + text.size() || !std::isfinite(value))
      fail("expected a finite number for " + what + ", found '" + text.substr(0, 40) + "'");
    ++next_;
    return value;
  }

 private:
  struct Token {
    std::string text;
    size_t line;
  };
  std::string path_;
  std::vector<Token> tokens_;
  size_t next_ = 0, last_line_ = 0;

  [[noreturn]] void raise(size_t line, const std::string& what) const {
    throw Error(ErrorCode::InvalidInput, path_ + ":" + std::to_string(line) + ": " + what);
  }
};

}  // namespace

std::string format_pairs(const PairList& pairs) {
  // Appended piece by piece: GCC 12 warns (-Wrestrict, falsely) about `" " + std::to_string(...)`.
  std::string text = std::to_string(pairs.size());
  text += '\n';
  for (const auto& entry : pairs) {
    text += std::to_string(entry.reference);
    text += '\n';
    text += std::to_string(entry.neighbours.size());
    for (const auto& n : entry.neighbours) {
      char item[64];
      std::snprintf(item, sizeof item, " %zu %.6g", n.view, n.score);
      text += item;
    }
    text += '\n';
  }
  return text;
}

PairList read_pairs(const std::string& path, size_t view_count) {
  Tokens tokens(path);
  constexpr size_t kMaxCount = size_t{1} << 30;
  const size_t count = tokens.integer("the number of entries", kMaxCount);
  PairList pairs;
  std::set<size_t> references;
  for (size_t e = 0; e < count; ++e) {
    PairEntry entry;
    entry.reference = tokens.integer("a reference view index", view_count);
    if (!references.insert(entry.reference).second)
      tokens.fail_last("reference view " + std::to_string(entry.reference) + " has a second entry");
    const size_t k = tokens.integer("the number of neighbours", view_count);
    std::set<size_t> seen;
    for (size_t i = 0; i < k; ++i) {
      Neighbour n;
      n.view = tokens.integer("a neighbour view index", view_count);
      if (n.view == entry.reference)
        tokens.fail_last("view " + std::to_string(n.view) + " is listed as its own neighbour");
      if (!seen.insert(n.view).second)
        tokens.fail_last("neighbour " + std::to_string(n.view) + " listed twice for view " +
                         std::to_string(entry.reference));
      n.score = tokens.number("the score of neighbour " + std::to_string(n.view));
      entry.neighbours.push_back(n);
    }
    pairs.push_back(std::move(entry));
  }
  if (!tokens.done()) tokens.fail("data after the " + std::to_string(count) + " entries the first line announces");
  return pairs;
}

void write_pairs(const std::string& path, const PairList& pairs) {
  const std::string text = format_pairs(pairs);
  write_file_atomically(path, std::vector<uint8_t>(text.begin(), text.end()));
}

}  // namespace vkdps::recon
