// Atomic output: write to a temporary name in the same folder, then rename.
// A run that fails midway never leaves a half-written file under its final name.
#pragma once
#include <filesystem>
#include <fstream>
#include <string>

namespace pirl {

// Writes `content` to `path` atomically. Throws RuntimeFailure on I/O errors.
void write_file_atomic(const std::filesystem::path& path, const std::string& content);

// Stream-style atomic writer. Data goes to "<path>.tmp.<pid>"; commit() renames
// it into place. If destroyed without commit(), the temporary file is removed.
class AtomicFile {
 public:
  explicit AtomicFile(std::filesystem::path path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  std::ostream& stream() { return out_; }
  const std::filesystem::path& temp_path() const { return tmp_; }
  void commit();

 private:
  std::filesystem::path path_;
  std::filesystem::path tmp_;
  std::ofstream out_;
  bool committed_ = false;
};

// Commits a file that some other writer (e.g. torch::save, gnuplot) produced
// at a temporary name: renames `tmp` to `path`.
void commit_file(const std::filesystem::path& tmp, const std::filesystem::path& path);

// Temporary name next to `path` for writers that need a file name.
std::filesystem::path temp_name_for(const std::filesystem::path& path);

}  // namespace pirl
