// A problem written by the user: a torch.nn.Module with named methods,
// scripted in Python (torch.jit.script(m).save("problem.pt")) and named by a
// config's top-level "module" key. Each part of the problem may come from it:
//   drift(x)          x: [N, n] -> [N, n]            f(x)
//   sigma(x)          x: [N, n] -> [N, n, m] or [N, n] (a diagonal σ(x))
//   features(x)       x: [N, n] -> [N, k]            p(x)
//   running_cost(xi)  xi: [N, k] -> [N]              r(ξ)
//   terminal_cost(xi) xi: [N, k] -> [N]              g(ξ) = r_T
//   barrier(xi)       xi: [N, k] -> [N]              safe set {barrier ≥ 0}
// Every call is batched float64 and differentiable (autograd runs through
// it for the reduction, the PINN's terminal transform and control).
#pragma once
#include <memory>
#include <string>
#include <vector>

namespace at {
class Tensor;
}
namespace torch::jit {
struct Module;
}

namespace pirl::systems {

class UserModule {
 public:
  // Loads `path` once per process (later opens share it). Throws InputError
  // naming `where` when the file is missing or is not TorchScript.
  static std::shared_ptr<const UserModule> open(const std::string& path, const std::string& where);

  const std::string& path() const { return path_; }
  bool has(const std::string& method) const;

  // Calls method(X). A method that throws is a RuntimeFailure naming the
  // file and the method; the result is a tensor of X's dtype and device.
  at::Tensor call(const std::string& method, const at::Tensor& X) const;

  // Calls method(X) on a probe batch and checks it against the config: the
  // method exists, returns a tensor of X's dtype whose shape is one of
  // `shapes` (−1: any size, the caller reads it off), with finite values.
  // Throws InputError naming `where`, the file, the method, the expected
  // shape(s) and what it got. `expect` describes the shapes in words.
  at::Tensor probe(const std::string& method, const at::Tensor& X, const std::vector<std::vector<long>>& shapes,
                   const std::string& expect, const std::string& where) const;

  // The scripted module itself, to embed in an exported model.
  const torch::jit::Module& module() const;

  ~UserModule();

 private:
  UserModule() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
};

// "[8, 100]" for sizes {8, 100}.
std::string shape_string(const std::vector<long>& sizes);

}  // namespace pirl::systems
