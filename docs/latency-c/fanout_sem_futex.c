/* The fan-out/fan-in of a lockstep tick with bare POSIX primitives, to cross-check the
 * bench raw floor (docs/latency.md). Usage: fanout_sem_futex N MODE
 *   MODE 0: the parent posts one semaphore per child, each child posts a shared reply
 *           semaphore, the parent waits for N replies (what supervisor::rawfloor does);
 *   MODE 1: the parent bumps one shared futex word and wakes every child with a single
 *           FUTEX_WAKE (the broadcast wake tried in docs/latency.md).
 * 2000 ticks; prints p50 and p99 of ticks 200..2000. Build: cc -O2 -o fanout_sem_futex
 * fanout_sem_futex.c -lpthread */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <semaphore.h>
#include <sys/mman.h>
#include <unistd.h>
#include <sys/wait.h>
#include <linux/futex.h>
#include <sys/syscall.h>
#include <stdatomic.h>
#include <time.h>
#include <string.h>
static long fut(atomic_uint *a, int op, unsigned v){return syscall(SYS_futex,a,op,v,NULL,NULL,0);}
static unsigned long long now(){struct timespec t;clock_gettime(CLOCK_MONOTONIC,&t);return t.tv_sec*1000000000ull+t.tv_nsec;}
int cmp(const void*a,const void*b){unsigned long long x=*(unsigned long long*)a,y=*(unsigned long long*)b;return x<y?-1:x>y;}
int main(int argc,char**argv){int n=atoi(argv[1]);int mode=atoi(argv[2]);int T=2000;
 char*m=mmap(0,64*(n+4),PROT_READ|PROT_WRITE,MAP_SHARED|MAP_ANONYMOUS,-1,0);
 atomic_uint*seq=(atomic_uint*)m; atomic_uint*done=(atomic_uint*)(m+64); sem_t*reply=(sem_t*)(m+128);
 sem_init(reply,1,0); for(int i=0;i<n;i++)sem_init((sem_t*)(m+192+64*i),1,0);
 for(int i=0;i<n;i++){if(fork()==0){unsigned last=0;sem_t*go=(sem_t*)(m+192+64*i);
   for(;;){ if(mode==0){sem_wait(go);} else {while(atomic_load(seq)==last) fut(seq,FUTEX_WAIT,last); last=atomic_load(seq);}
     if(atomic_load(done))_exit(0); sem_post(reply);} }}
 unsigned long long*lat=malloc(8*T);
 for(int k=0;k<T;k++){unsigned long long t0=now();
   if(mode==0){for(int i=0;i<n;i++)sem_post((sem_t*)(m+192+64*i));} else {atomic_fetch_add(seq,1); fut(seq,FUTEX_WAKE,0x7fffffff);}
   for(int i=0;i<n;i++)sem_wait(reply);
   lat[k]=now()-t0;}
 atomic_store(done,1); if(mode==0){for(int i=0;i<n;i++)sem_post((sem_t*)(m+192+64*i));} else {atomic_fetch_add(seq,1); fut(seq,FUTEX_WAKE,0x7fffffff);}
 while(wait(NULL)>0);
 qsort(lat+200,T-200,8,cmp); printf("n=%d mode=%s p50=%llu us p99=%llu\n",n,mode?"futex-bcast":"sem",lat[200+(T-200)/2]/1000,lat[200+(T-200)*99/100]/1000);}
