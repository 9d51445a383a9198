/* placeholder: being written; skipped */
int main(void) { return 77; }
