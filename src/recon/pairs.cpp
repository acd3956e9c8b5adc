#include "recon/pairs.hpp"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "util/text.hpp"
#include "vkdps/error.hpp"

namespace vkdps::recon {
namespace {

// The most bytes a pair file of a scene of `view_count` views needs: each of
// its at most 1 + V * (2 + 2 (V - 1)) numbers (the count, then per reference
// its index, its neighbour count and every other view with a score) in
// kNumberBytes with its separator, plus room for stray spaces; and never more
// than kMaxPairFileBytes. A larger file is refused by its size, before
// anything of it is read or parsed, so a huge file costs nothing.
constexpr uint64_t kNumberBytes = 48, kSlackBytes = 4096;
constexpr uint64_t kMaxPairFileBytes = uint64_t{64} << 20;

uint64_t pair_file_budget(size_t view_count) {
  const double numbers = 1 + 2.0 * view_count * static_cast<double>(view_count);
  const double bytes = kSlackBytes + kNumberBytes * numbers;
  return bytes >= static_cast<double>(kMaxPairFileBytes) ? kMaxPairFileBytes : static_cast<uint64_t>(bytes);
}

// Tokens of a pair file with the line each came from, for messages. The file
// is read whole (its budget is small) and checked to read back whole, then
// tokenised as the parser asks: nothing but the pair list grows with it.
class Tokens {
 public:
  Tokens(const std::string& path, size_t view_count) : path_(path) {
    const std::vector<uint8_t> bytes = read_file_bounded(
        path, pair_file_budget(view_count), "a pair file of a scene of " + std::to_string(view_count) + " views");
    text_.assign(bytes.begin(), bytes.end());
    advance();
  }

  bool done() const { return token_.empty(); }

  // At the next token (or the file's end): what is there is wrong or missing.
  [[noreturn]] void fail(const std::string& what) const { raise(line_, what); }
  // At the token just read: it is well formed but contradicts the rest.
  [[noreturn]] void fail_last(const std::string& what) const { raise(last_line_, what); }

  size_t integer(const std::string& what, size_t limit) {
    if (done()) fail("expected " + what + ", found the end of the file");
    size_t value = 0;
    const auto [end, status] = std::from_chars(token_.data(), token_.data() + token_.size(), value);
    if (status != std::errc() || end != token_.data() + token_.size())
      fail("expected a non-negative integer for " + what + ", found '" + printable(token_, 40) + "'");
    if (value >= limit)
      fail(what + " " + printable(token_, 40) + " is out of range (the scene has " + std::to_string(limit) + " views)");
    advance();
    return value;
  }

  double number(const std::string& what) {
    if (done()) fail("expected " + what + ", found the end of the file");
    double value = 0;
    const auto [end, status] = std::from_chars(token_.data(), token_.data() + token_.size(), value);
    if (status != std::errc() || end != token_.data() + token_.size() || !std::isfinite(value))
      fail("expected a finite number for " + what + ", found '" + printable(token_, 40) + "'");
    advance();
    return value;
  }

 private:
  std::string path_, text_;
  size_t pos_ = 0, line_ = 1, last_line_ = 1;
  std::string_view token_;  // the next token, empty at the end

  // Moves to the token after the current one, counting lines on the way.
  void advance() {
    last_line_ = line_;
    const auto space = [](char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f'; };
    while (pos_ < text_.size() && space(text_[pos_])) line_ += text_[pos_++] == '\n';
    const size_t start = pos_;
    while (pos_ < text_.size() && !space(text_[pos_])) ++pos_;
    token_ = std::string_view(text_).substr(start, pos_ - start);
    // At the end, the last line, as a line reader counts them (a final
    // newline starts none).
    if (token_.empty())
      line_ =
          static_cast<size_t>(std::count(text_.begin(), text_.end(), '\n')) + (!text_.empty() && text_.back() != '\n');
  }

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
  Tokens tokens(path, view_count);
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
