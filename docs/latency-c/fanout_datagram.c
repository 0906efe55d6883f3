/* The same fan-out/fan-in with unix datagram sockets (a socketpair per child, one shared
 * reply socketpair), as iceoryx2 default event uses them. Usage: fanout_datagram N.
 * Build: cc -O2 -o fanout_datagram fanout_datagram.c */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>
#include <sys/wait.h>
#include <time.h>
#include <string.h>
static unsigned long long now(){struct timespec t;clock_gettime(CLOCK_MONOTONIC,&t);return t.tv_sec*1000000000ull+t.tv_nsec;}
int cmp(const void*a,const void*b){unsigned long long x=*(unsigned long long*)a,y=*(unsigned long long*)b;return x<y?-1:x>y;}
int main(int argc,char**argv){int n=atoi(argv[1]);int T=2000;
 int up[2]; socketpair(AF_UNIX,SOCK_DGRAM,0,up); /* children -> parent */
 int *down=malloc(sizeof(int)*2*n);
 for(int i=0;i<n;i++) socketpair(AF_UNIX,SOCK_DGRAM,0,down+2*i);
 for(int i=0;i<n;i++){ if(fork()==0){ char b[16]; int fd=down[2*i+1];
    for(;;){ ssize_t r=recv(fd,b,sizeof b,0); if(r<=0) continue; if(b[0]=='q') _exit(0); send(up[1],b,1,0);} } }
 unsigned long long*lat=malloc(8*T); char b[16]={'t'};
 for(int k=0;k<T;k++){unsigned long long t0=now();
   for(int i=0;i<n;i++) send(down[2*i],b,1,0);
   for(int i=0;i<n;i++){ char r[16]; recv(up[0],r,sizeof r,0);} lat[k]=now()-t0;}
 b[0]='q'; for(int i=0;i<n;i++) send(down[2*i],b,1,0);
 while(wait(NULL)>0);
 qsort(lat+200,T-200,8,cmp); printf("n=%d unix-datagram p50=%llu us p99=%llu\n",n,lat[200+(T-200)/2]/1000,lat[200+(T-200)*99/100]/1000);}
