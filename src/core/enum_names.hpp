// String forms of choice enums: one table per enum, so that a config file,
// a message and metrics.json spell a choice the same way, and code outside
// io compares enumerators, never strings.
//
// An enum E with string forms declares, next to it and in its own namespace,
//   constexpr std::array<EnumName<E>, N> enum_names(E) { return {{{E::a, "a"}, ...}}; }
// (found by argument-dependent lookup). The table's order is the order in
// which messages list the choices.
#pragma once
#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace pirl {

template <class E>
struct EnumName {
  E value;
  const char* name;
};

// The string form of `e` ("?" for a value outside its table).
template <class E>
const char* enum_name(E e) {
  for (const auto& n : enum_names(E{}))
    if (n.value == e) return n.name;
  return "?";
}

// The enumerator spelled `s`, or nullopt.
template <class E>
std::optional<E> parse_enum(std::string_view s) {
  for (const auto& n : enum_names(E{}))
    if (s == n.name) return n.value;
  return std::nullopt;
}

// The string forms of `values`, in their order (every enumerator when empty).
template <class E>
std::vector<std::string> enum_name_list(const std::vector<E>& values = {}) {
  std::vector<std::string> out;
  if (values.empty())
    for (const auto& n : enum_names(E{})) out.emplace_back(n.name);
  for (E v : values) out.emplace_back(enum_name(v));
  return out;
}

}  // namespace pirl
