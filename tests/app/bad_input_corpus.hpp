// The bad-input corpus: malformed configs (tests/data/bad_configs), dataset
// CSVs (tests/data/bad_datasets) and TorchScript / points files
// (tests/data/bad_models). Each folder's expect.json records, per case, what
// the CLI is run with, its exit code, a message fragment and a location
// fragment (a JSON path, or file:line[:col] / column). A case passes when the
// run exits with that code, stderr holds both fragments, and the run
// directory holds no file at all (no result under its final name, no
// temporary left behind).
#pragma once
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/script.h>

#include "models/field.hpp"
#include "support/test_support.hpp"

namespace pirl::test::corpus {

namespace fs = std::filesystem;

struct Case {
  std::string name;               // "bad_configs/unknown_top.json"
  std::vector<std::string> args;  // pirl <args...>
  fs::path out;                   // the run directory the case must leave empty
  int exit = 2;
  std::string message, where;
};

inline std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (size_t p = s.find(from); p != std::string::npos; p = s.find(from, p + to.size())) s.replace(p, from.size(), to);
  return s;
}

inline std::string slug(std::string s) {
  for (auto& c : s)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_') c = '_';
  return s;
}

inline fs::path corpus_dir(const std::string& name) { return fs::path(source_path("tests/data/" + name)); }

// Regular files below `dir` (recursive).
inline std::vector<fs::path> files_under(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  if (!fs::exists(dir, ec)) return out;
  for (auto it = fs::recursive_directory_iterator(dir, ec); it != fs::recursive_directory_iterator(); ++it)
    if (it->is_regular_file()) out.push_back(it->path());
  return out;
}

inline std::vector<Case> config_cases(const fs::path& scratch) {
  const fs::path dir = corpus_dir("bad_configs");
  const auto m = read_json(dir / "expect.json");
  std::vector<Case> cases;
  for (auto it = m["cases"].begin(); it != m["cases"].end(); ++it) {
    const auto& e = it.value();
    Case c;
    c.name = "bad_configs/" + it.key();
    c.out = scratch / slug(c.name) / "out";
    const std::string config = e.value("config", it.key());
    c.args = {e.value("command", std::string("reduce")), (dir / config).string(), "--out", c.out.string(), "-q"};
    for (const auto& a : e.value("args", std::vector<std::string>()))
      c.args.push_back(replace_all(replace_all(a, "{out}", c.out.string()), "{corpus}", dir.string()));
    c.exit = e.at("exit");
    c.message = e.at("message");
    c.where = e.at("where");
    cases.push_back(c);
  }
  return cases;
}

inline std::vector<Case> dataset_cases(const fs::path& scratch) {
  const fs::path dir = corpus_dir("bad_datasets");
  const auto m = read_json(dir / "expect.json");
  std::vector<Case> cases;
  for (auto it = m["cases"].begin(); it != m["cases"].end(); ++it) {
    Case c;
    c.name = "bad_datasets/" + it.key();
    c.out = scratch / slug(c.name) / "out";
    c.args = {"train", (dir / m["config"].get<std::string>()).string(), "--data", (dir / it.key()).string(),
              "--out", c.out.string(), "-q"};
    c.message = it.value().at("message");
    c.where = it.value().at("where");
    cases.push_back(c);
  }
  return cases;
}

// The models the model cases name with '@', written into `dir`.
inline void generate_models(const fs::path& dir) {
  fs::create_directories(dir);
  models::FieldOptions o;
  o.k = 2;
  o.net.hidden = {4, 4};
  o.output = models::OutputTransform::identity;
  o.seed = 3;
  models::PinnField field(o);
  const fs::path valid = dir / "valid.pt";
  models::export_torchscript(field, valid.string());
  const std::string bytes = read_text(valid);
  std::ofstream(dir / "truncated.pt", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  // Overwrite the middle third (records and, for a small model, the central
  // directory's neighbourhood) with a pattern.
  std::string flipped = bytes;
  for (size_t i = flipped.size() / 3; i < 2 * flipped.size() / 3; ++i) flipped[i] = char(0xA5 ^ (i & 0xFF));
  std::ofstream(dir / "flipped.pt", std::ios::binary) << flipped;
  {
    torch::jit::Module m("NotPirl");
    m.define("def forward(self, xi: Tensor, t: Tensor) -> Tensor:\n    return xi + t\n");
    m.save((dir / "not_pirl.pt").string());
  }
  {
    torch::jit::Module m("BadShape");
    m.register_attribute("k", c10::IntType::get(), int64_t(2));
    m.register_attribute("output", c10::StringType::get(), std::string("identity"));
    m.define("def forward(self, xi: Tensor, t: Tensor) -> Tensor:\n    return torch.cat([xi, t], 1)\n");
    m.save((dir / "bad_shape.pt").string());
  }
}

inline std::vector<Case> model_cases(const fs::path& scratch) {
  const fs::path dir = corpus_dir("bad_models");
  const fs::path gen = scratch / "generated_models";
  generate_models(gen);
  const auto m = read_json(dir / "expect.json");
  std::vector<Case> cases;
  for (auto it = m["cases"].begin(); it != m["cases"].end(); ++it) {
    const auto& e = it.value();
    Case c;
    c.name = "bad_models/" + it.key();
    c.out = scratch / slug(c.name) / "out";
    const std::string model = e.at("model");
    const fs::path model_path = model[0] == '@' ? gen / (model.substr(1) + ".pt") : dir / model;
    c.args = {"predict", model_path.string(), "--points", (dir / e.value("points", std::string("points_ok.csv"))).string(),
              "--predictions", (c.out / "predictions.csv").string(), "-q"};
    c.exit = e.at("exit");
    c.message = e.at("message");
    c.where = e.at("where");
    cases.push_back(c);
  }
  return cases;
}

// Every file of a corpus folder is used by some case (so none is silently
// skipped), and every case's input exists unless it is about a missing file.
inline void expect_manifest_covers(const std::string& folder, const std::vector<Case>& cases,
                                   const std::set<std::string>& extra_used = {}) {
  std::set<std::string> used = extra_used;
  used.insert("expect.json");
  const fs::path dir = corpus_dir(folder);
  for (const auto& c : cases)
    for (const auto& a : c.args) {
      fs::path p(a);
      if (p.parent_path() == dir) {
        used.insert(p.filename().string());
        // A dataset's meta file goes with it.
        if (p.extension() == ".csv") used.insert(p.stem().string() + ".meta.json");
      }
    }
  for (const auto& f : fs::directory_iterator(dir))
    EXPECT_TRUE(used.count(f.path().filename().string())) << folder << "/" << f.path().filename().string()
                                                          << " is not used by any case in expect.json";
}

// Checks one run against its case; returns whether it passed.
inline bool check_case(const Case& c, const CliResult& r) {
  bool ok = true;
  if (r.exit_code != c.exit) {
    ADD_FAILURE() << c.name << ": exit " << r.exit_code << ", want " << c.exit << "\nstderr: " << r.err;
    ok = false;
  }
  if (r.err.find(c.message) == std::string::npos) {
    ADD_FAILURE() << c.name << ": stderr lacks the message \"" << c.message << "\"\nstderr: " << r.err;
    ok = false;
  }
  if (r.err.find(c.where) == std::string::npos) {
    ADD_FAILURE() << c.name << ": stderr lacks the location \"" << c.where << "\"\nstderr: " << r.err;
    ok = false;
  }
  for (const auto& f : files_under(c.out)) {
    ADD_FAILURE() << c.name << ": left a file in its run directory: " << f.string();
    ok = false;
  }
  return ok;
}

}  // namespace pirl::test::corpus
