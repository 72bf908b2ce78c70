// pirl <command> CONFIG.json [--out DIR] [--seed N] [--threads N] [--set key.path=value]...
#include <iostream>

#include "app/cli.hpp"

int main(int argc, char** argv) { return pirl::app::run_cli(argc, argv, std::cerr); }
