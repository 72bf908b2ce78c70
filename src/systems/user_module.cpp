#include "systems/user_module.hpp"

#include <filesystem>
#include <map>
#include <mutex>
#include <sstream>

#include <torch/script.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/printable.hpp"

namespace pirl::systems {

struct UserModule::Impl {
  mutable torch::jit::Module module;
};

std::string shape_string(const std::vector<long>& sizes) {
  std::ostringstream s;
  s << "[";
  for (size_t i = 0; i < sizes.size(); ++i) s << (i ? ", " : "") << (sizes[i] < 0 ? std::string("*") : std::to_string(sizes[i]));
  s << "]";
  return s.str();
}

namespace {
std::vector<long> sizes_of(const at::Tensor& t) {
  std::vector<long> v;
  for (auto s : t.sizes()) v.push_back(long(s));
  return v;
}

// The argument's name in messages: x for the state methods, xi for the feature ones.
const char* argument_of(const std::string& method) {
  return method == "drift" || method == "sigma" || method == "features" || method == "lift" ? "x" : "xi";
}
}  // namespace

std::shared_ptr<const UserModule> UserModule::open(const std::string& path, const std::string& where) {
  static std::mutex mu;
  static std::map<std::string, std::shared_ptr<const UserModule>> cache;
  std::error_code ec;
  const std::string key = std::filesystem::weakly_canonical(path, ec).string();
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(key);
  if (it != cache.end()) return it->second;
  if (!std::filesystem::is_regular_file(path, ec))
    throw InputError(where + ": cannot open the problem module \"" + printable(path) + "\"");
  std::shared_ptr<UserModule> m(new UserModule());
  m->impl_ = std::make_unique<Impl>();
  m->path_ = path;
  try {
    m->impl_->module = torch::jit::load(path, c10::kCPU);
  } catch (const c10::Error& e) {
    throw InputError(where + ": \"" + printable(path) + "\" is not a TorchScript module (write it with "
                     "torch.jit.script(module).save(path)): " + printable(e.what_without_backtrace()));
  }
  m->impl_->module.eval();
  cache[key] = m;
  return m;
}

UserModule::~UserModule() = default;

bool UserModule::has(const std::string& method) const { return bool(impl_->module.find_method(method)); }

const torch::jit::Module& UserModule::module() const { return impl_->module; }

at::Tensor UserModule::call(const std::string& method, const at::Tensor& X) const {
  c10::IValue out;
  try {
    out = impl_->module.get_method(method)({X});
  } catch (const std::exception& e) {
    std::string what = e.what();
    if (auto* ce = dynamic_cast<const c10::Error*>(&e)) what = ce->what_without_backtrace();
    throw RuntimeFailure("problem module \"" + printable(path_) + "\": " + method + "(" + argument_of(method) +
                         ") failed on a batch of " + std::to_string(X.size(0)) + " states: " + printable(what));
  }
  if (!out.isTensor())
    throw RuntimeFailure("problem module \"" + printable(path_) + "\": " + method + " returned a " +
                         out.type()->str() + ", expected a tensor");
  at::Tensor t = out.toTensor();
  if (t.scalar_type() != X.scalar_type() || t.device() != X.device()) t = t.to(X.options());
  return t;
}

at::Tensor UserModule::probe(const std::string& method, const at::Tensor& X,
                             const std::vector<std::vector<long>>& shapes, const std::string& expect,
                             const std::string& where) const {
  const std::string arg = argument_of(method);
  const std::string head = where + ": \"" + printable(path_) + "\": " + method + "(" + arg + ")";
  if (!has(method))
    throw InputError(where + ": \"" + printable(path_) + "\" has no method " + method + "(" + arg +
                     "); define it on the module (decorate it with @torch.jit.export)");
  c10::IValue out;
  try {
    torch::NoGradGuard ng;
    out = impl_->module.get_method(method)({X});
  } catch (const std::exception& e) {
    std::string what = e.what();
    if (auto* ce = dynamic_cast<const c10::Error*>(&e)) what = ce->what_without_backtrace();
    throw InputError(head + " fails on a probe batch " + shape_string(sizes_of(X)) + ": " + printable(what));
  }
  if (!out.isTensor()) throw InputError(head + " returned a " + out.type()->str() + ", expected a tensor " + expect);
  at::Tensor t = out.toTensor();
  const std::vector<long> got = sizes_of(t);
  bool match = false;
  for (const auto& s : shapes) {
    if (s.size() != got.size()) continue;
    bool ok = true;
    for (size_t d = 0; d < s.size(); ++d) ok &= s[d] < 0 || s[d] == got[d];
    match |= ok;
  }
  if (!match) {
    std::string want;
    for (size_t i = 0; i < shapes.size(); ++i) want += (i ? " or " : "") + shape_string(shapes[i]);
    throw InputError(head + " returned shape " + shape_string(got) + " for a probe batch " +
                     shape_string(sizes_of(X)) + ", expected " + want + " " + expect);
  }
  if (t.scalar_type() != X.scalar_type())
    throw InputError(head + " returned " + std::string(c10::toString(t.scalar_type())) + ", expected " +
                     c10::toString(X.scalar_type()) + " (compute in the input's dtype)");
  at::Tensor bad = torch::isfinite(t).logical_not().nonzero();
  if (bad.size(0) > 0) {
    std::ostringstream s;
    s << head << " returned a non-finite value at index [";
    for (int64_t d = 0; d < bad.size(1); ++d) s << (d ? ", " : "") << bad[0][d].item<int64_t>();
    s << "] of a probe batch " << shape_string(sizes_of(X));
    throw InputError(s.str());
  }
  return t;
}

}  // namespace pirl::systems
